# The documentation site: `make docs` builds it into site/ (offline, strict).
# MkDocs + Material + mkdocstrings rather than Sphinx: the chapters are Markdown already, the
# Google-style docstrings render as they are, mkdocstrings reads the package statically (the
# docs build needs neither Pinocchio nor Numba), and Material's offline plugin makes the built
# site browsable from disk, search included.
site_name: qbss_pin
site_description: >-
  Adaptive control of electrically driven cooperative manipulators with the q-analogue of the
  Bernstein-Schurer-Stancu operator, on Pinocchio
docs_dir: docs
site_dir: site
use_directory_urls: false   # pages as files: the site opens from disk (file://)
strict: true                # a warning fails the build
validation:
  omitted_files: warn       # a chapter missing from the nav
  absolute_links: warn
  unrecognized_links: warn
  anchors: warn             # page.md#no-such-heading

theme:
  name: material
  font: false               # no web fonts: the system's
  features:
    - navigation.sections
    - navigation.indexes
    - content.code.copy
    - search.highlight

extra:
  api: {package: qbss_pin, src: ., examples: examples}   # read by docs_gen/hooks.py
  polyfills:                # vendored (npm iframe-worker, MIT): no CDN script
    - assets/javascripts/iframe-worker-shim.js
  generator: false

plugins:
  - search
  - offline                 # search and navigation from file://
  - autorefs
  - mkdocstrings:
      default_handler: python
      handlers:
        python:
          paths: [.]        # static analysis: the package is not imported
          inventories: []   # nothing fetched from the network
          options:
            extensions: [docs_gen/sphinx_roles.py]   # :class:`X` -> cross-reference
            scoped_crossrefs: true
            docstring_style: google
            heading_level: 1
            show_root_heading: true
            show_root_full_path: false
            show_source: false
            show_signature_annotations: true
            separate_signature: true
            members_order: source
            merge_init_into_class: true
            show_if_no_docstring: false
            filters: ["!^_"]

hooks:
  - docs_gen/hooks.py

markdown_extensions:
  - admonition
  - attr_list
  - md_in_html
  - tables
  - toc:
      permalink: true
  - pymdownx.details
  - pymdownx.highlight:
      anchor_linenums: true
  - pymdownx.inlinehilite
  - pymdownx.superfences
  - mdx_truly_sane_lists:
      nested_indent: 2
      truly_sane: true
  - pymdownx.snippets:
      base_path: [!relative $config_dir]
      check_paths: true

nav:
  - Home: index.md
  - Getting started: getting-started.md
  - The paper and our departures: paper.md
  - Chapters:
      - The cell model: object-space-dynamics.md
      - The q-BSS approximator: qbss.md
      - Seven approximators: approximators.md
      - Controllers: controllers.md
      - Simulation: simulation.md
      - Meshcat: viewer.md
      - URDF swapping: urdf-swapping.md
      - Real robots: real-robots.md
      - Sweeps: sweeps.md
      - Stability: stability.md
      - Performance: performance.md
  - The library:
      - Layout: architecture.md
      - Extending it: extending.md
      - Spatial cells (design): spatial-cells-design.md
  - Gallery: gallery/
  - API reference: reference/
