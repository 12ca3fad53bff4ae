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
  api:                      # read by docs_gen/hooks.py
    package: qbss_pin
    src: .
    examples: examples
    # The API reference by layer (qbss_pin/<key>/ or qbss_pin/<key>.py), in this order; a
    # public name is placed by the module that defines it.
    layers:
      - model: The cell model
      - approximation: Approximation
      - control: Control
      - plant: The plant
      - simulation: Simulation
      - studies: Studies
      - sweeps: Sweeps
      - viewer: The viewer
      - errors: Errors
    layer_of:               # names defined outside the layers' folders
      __version__: errors   # qbss_pin/_version.py: the foundation layer, as errors.py is
  polyfills:                # vendored (npm iframe-worker, MIT): no CDN script
    - assets/javascripts/iframe-worker-shim.js
  generator: false

# Equations: LaTeX in the chapters ($...$, $$...$$), left as text by pymdownx.arithmatex
# (generic mode) and typeset in the browser by KaTeX, vendored under docs/assets/katex (no CDN;
# see VENDORED.txt there), so the pages typeset from disk with the network off.
extra_css:
  - assets/katex/katex.min.css
  - assets/stylesheets/math.css
extra_javascript:
  - assets/katex/katex.min.js
  - assets/javascripts/katex-init.js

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
  - pymdownx.arithmatex:
      generic: true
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
  - A tour of the package: tour.md
  - The paper and our departures: paper.md
  - Fidelity: fidelity.md
  - Chapters:
      - The cell model: object-space-dynamics.md
      - The q-BSS approximator: qbss.md
      - Seven approximators: approximators.md
      - Controllers: controllers.md
      - Simulation: simulation.md
      - On a real controller: digital-control.md
      - Meshcat: viewer.md
      - URDF swapping: urdf-swapping.md
      - Real robots: real-robots.md
      - Spatial cells: spatial-cells.md
      - Sweeps: sweeps.md
      - Stability: stability.md
      - Performance: performance.md
  - The library:
      - Layout: architecture.md
      - Extending it: extending.md
      - Spatial cells (design): spatial-cells-design.md
  - Gallery: gallery/
  - API reference: reference/
