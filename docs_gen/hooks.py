"""MkDocs hooks: generate the home, API reference and gallery pages; fix links that leave docs/.

Loaded by ``hooks: [docs_gen/hooks.py]`` in mkdocs.yml (plain MkDocs >= 1.6, no plugin).
Nothing is written to docs/: generated pages exist only inside the build.

- ``index.md``: README.md, its links rewritten from the repository root to docs/.
- ``reference/<Name>.md``: one page per name in ``PACKAGE.__all__`` with ``::: PACKAGE.<Name>``.
- ``reference/index.md`` and ``reference/<layer>/index.md``: the reference by layer of the
  package (``extra.api.layers``): each layer's purpose (its ``__init__`` docstring) and a table
  of its public names with their one-line summaries. A name's layer is the package folder of
  the module that defines it (``_EXPORTS`` in ``__init__.py``, else its imports); a name
  defined outside every layer must be placed by ``extra.api.layer_of`` or the strict build
  fails naming it.
- ``gallery/<stem>.md``: one page per ``examples/*.py``: docstring, figure
  ``docs/images/gallery/<stem>.png`` if the example makes one, and the code (pymdownx.snippets).
- In mkdocs.yml's nav the entries ``reference/`` and ``gallery/`` are replaced by those pages.
- In every chapter, a relative link that leaves docs/ is rewritten (see ``_map_outside``); one
  that cannot be mapped is left alone, so ``mkdocs build --strict`` fails on it.
"""

from __future__ import annotations

import ast
import logging
import os
import posixpath
import re
from pathlib import Path, PurePosixPath

from mkdocs.structure.files import File, Files

log = logging.getLogger("mkdocs.hooks.docs_gen")

ROOT = Path(__file__).resolve().parents[1]
# All set from mkdocs.yml `extra.api` in on_config (paths relative to ROOT):
#   package: NAME, src: DIR holding the package, examples: DIR, extra_objects: [dotted, ...],
#   only_reference: bool, source_url: base URL for links to source files (optional).
PACKAGE = "qbss_pin"
INIT = ROOT / "src" / PACKAGE / "__init__.py"
EXAMPLES = ROOT / "examples"
DOCS_DIR = ROOT / "docs"  # set from config.docs_dir in on_config
EXTRA_OBJECTS: list[str] = []  # extra.api.extra_objects: dotted paths documented besides __all__
ONLY_REFERENCE = False  # extra.api.only_reference: generate the API reference pages only
GALLERY_FIGURES = "images/gallery"  # inside docs/
# Base URL of a browsable copy of the repository for links to source files, or None (then a
# link to a source file is replaced by its text, with an INFO message).
SOURCE_URL: str | None = None
# The layers of the API reference (extra.api.layers): (key, title); the key is the package
# folder (qbss_pin/<key>/) or module (qbss_pin/<key>.py) whose names the layer holds.
LAYERS: list[tuple[str, str]] = []
LAYER_OF: dict[str, str] = {}  # extra.api.layer_of: name -> layer key, for names defined elsewhere

_LINK = re.compile(r"(!?\[[^\]]*\]\()([^)\s]+)((?:\s+\"[^\"]*\")?\))")
_FENCE = re.compile(r"^(```|~~~)")


def public_names(init: Path | None = None) -> list[str]:
    """The literal ``__all__`` of the package, read statically (nothing is imported)."""
    init = init or INIT
    for node in ast.parse(init.read_text(encoding="utf-8")).body:
        if isinstance(node, ast.Assign) and any(
            isinstance(t, ast.Name) and t.id == "__all__" for t in node.targets
        ):
            return list(ast.literal_eval(node.value))
    raise RuntimeError(f"{init} has no literal __all__")


def examples() -> list[Path]:
    """The example scripts of the gallery, in file-name order."""
    return sorted(EXAMPLES.glob("*.py"))


def _example_title(script: Path) -> tuple[str, str]:
    doc = ast.get_docstring(ast.parse(script.read_text(encoding="utf-8"))) or script.stem
    title, _, rest = doc.partition("\n")
    return title.strip().rstrip("."), rest.strip()


# ---------------------------------------------------------------------------------------------
# the reference by layer

_ROLE = re.compile(r":(?:py:)?(?:class|func|meth|attr|mod|obj|exc|data|const):`(~?)([^`<>]+?)`")


def exported_modules(init: Path | None = None) -> dict[str, str]:
    """Each public name and the dotted module that defines it, read statically.

    From the package's literal ``_EXPORTS`` dict (lazy exports) where there is one, and from
    its ``from X import name`` statements (``if TYPE_CHECKING:`` blocks included) otherwise.
    """
    init = init or INIT
    tree = ast.parse(init.read_text(encoding="utf-8"))
    found: dict[str, str] = {}
    for node in ast.walk(tree):
        if isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            for alias in node.names:
                found.setdefault(alias.asname or alias.name, node.module)
    for node in tree.body:
        target = node.target if isinstance(node, ast.AnnAssign) else None
        if isinstance(node, ast.Assign) and len(node.targets) == 1:
            target = node.targets[0]
        if isinstance(target, ast.Name) and target.id == "_EXPORTS" and node.value is not None:
            found.update(ast.literal_eval(node.value))
    return found


def layer_of(name: str, module: str | None) -> str | None:
    """The key of the layer that holds ``name`` (defined in ``module``), or None if none does."""
    if name in LAYER_OF:
        return LAYER_OF[name]
    keys = {key for key, _ in LAYERS}
    if module and module.startswith(PACKAGE + "."):
        part = module.split(".")[1]
        if part in keys:
            return part
    return None


def layers() -> tuple[dict[str, list[str]], list[tuple[str, str | None]]]:
    """The public names by layer key (in ``__all__`` order) and the unplaced (name, module)."""
    modules = exported_modules()
    placed: dict[str, list[str]] = {key: [] for key, _ in LAYERS}
    unplaced: list[tuple[str, str | None]] = []
    for name in public_names():
        key = layer_of(name, modules.get(name))
        if key in placed:
            placed[key].append(name)
        else:
            unplaced.append((name, modules.get(name)))
    return placed, unplaced


def _module_file(module: str) -> Path | None:
    base = INIT.parent.parent.joinpath(*module.split("."))
    for path in (base.with_suffix(".py"), base / "__init__.py"):
        if path.is_file():
            return path
    return None


def _docstring_of(name: str, module: str, depth: int = 0) -> str | None:
    """The docstring of ``name`` in ``module``, following re-exports (read statically)."""
    path = _module_file(module)
    if path is None or depth > 4:
        return None
    tree = ast.parse(path.read_text(encoding="utf-8"))
    body = tree.body
    for i, node in enumerate(body):
        if isinstance(node, ast.ClassDef | ast.FunctionDef | ast.AsyncFunctionDef):
            if node.name == name:
                return ast.get_docstring(node)
        elif isinstance(node, ast.Assign | ast.AnnAssign):
            targets = node.targets if isinstance(node, ast.Assign) else [node.target]
            if any(isinstance(t, ast.Name) and t.id == name for t in targets):
                nxt = body[i + 1] if i + 1 < len(body) else None  # an attribute docstring
                if isinstance(nxt, ast.Expr) and isinstance(nxt.value, ast.Constant):
                    return str(nxt.value.value)
                return None
    for node in ast.walk(tree):
        if isinstance(node, ast.ImportFrom) and node.module:
            for alias in node.names:
                if (alias.asname or alias.name) == name:
                    source = node.module
                    if node.level:  # relative import
                        parts = module.split(".")
                        keep = parts if path.name == "__init__.py" else parts[:-1]
                        source = ".".join([*keep[: len(keep) - node.level + 1], node.module])
                    return _docstring_of(alias.name, source, depth + 1)
    return None


def _inline_rst(text: str, page_dir: str) -> str:
    """Docstring text as Markdown: roles as links (public names) or code, ``x`` as `x`."""

    def role(m: re.Match) -> str:
        tilde, target = m.groups()
        target = target.strip().removesuffix("()")
        shown = target.rsplit(".", 1)[-1] if tilde else target
        last = target.rsplit(".", 1)[-1]
        if last in set(public_names()):
            return f"[`{shown}`]({posixpath.relpath(f'reference/{last}.md', page_dir)})"
        full = target if target.startswith(PACKAGE) else f"{PACKAGE}.{target}"
        return f'<autoref identifier="{full}" optional><code>{shown}</code></autoref>'

    text = _ROLE.sub(role, text)
    return re.sub(r"``([^`]+)``", r"`\1`", text)


def _comment_doc(name: str) -> str | None:
    """The ``#:`` comment above ``name`` in the package's ``__init__.py`` (e.g. __version__)."""
    text = INIT.read_text(encoding="utf-8")
    m = re.search(rf"^#: ([^\n]+(?:\n#: [^\n]+)*)\n{re.escape(name)}\s*[:=]", text, re.M)
    return m.group(1).replace("\n#: ", " ") if m else None


def summary(name: str, module: str | None) -> str:
    """The one-line summary of a public name: the first line of its docstring ('' if none)."""
    doc = _docstring_of(name, module) if module else None
    doc = doc or _comment_doc(name)
    return (doc or "").strip().split("\n\n")[0].replace("\n", " ").strip()


def layer_purpose(key: str) -> str:
    """What the layer is for: its ``__init__`` (or module) docstring, as Markdown."""
    path = _module_file(f"{PACKAGE}.{key}")
    doc = ast.get_docstring(ast.parse(path.read_text(encoding="utf-8"))) if path else None
    if not doc:
        raise RuntimeError(f"layer {key!r} of extra.api.layers: no {PACKAGE}/{key} docstring")
    return doc


def _names_table(names: list[str], page_dir: str) -> list[str]:
    modules = exported_modules()
    lines = ["| name | what it is |", "| --- | --- |"]
    for name in names:
        text = _inline_rst(summary(name, modules.get(name)), page_dir).replace("|", "\\|")
        if not text:
            log.warning("qbss_pin.%s has no docstring summary for the API reference", name)
        link = posixpath.relpath(f"reference/{name}.md", page_dir)
        lines.append(f"| [`{name}`]({link}) | {text} |")
    return lines


def reference_pages() -> dict[str, str]:
    """The pages of the reference by layer: ``reference/index.md`` and one per layer."""
    placed, unplaced = layers()
    for name, module in unplaced:
        log.warning(
            "API reference: %s.%s (defined in %s) is in no layer; layers are %s. Define it in "
            "a layer's package or place it with extra.api.layer_of in mkdocs.yml",
            PACKAGE, name, module or "an unknown module", ", ".join(k for k, _ in LAYERS),
        )  # fmt: skip
    index = [
        "# API reference",
        "",
        f"Every public name of `{PACKAGE}` (`import {PACKAGE} as qp`; `{PACKAGE}.__all__`), by",
        "the layer of the package that defines it, from the cell's mechanics up to the studies",
        "and sweeps (docs: [Layout](../architecture.md)). Each name has its own page; each",
        "layer's page says what the layer is for.",
        "",
    ]
    pages: dict[str, str] = {}
    for key, title in LAYERS:
        first = layer_purpose(key).split("\n\n")[0].replace("\n", " ")
        index += [f"## {title} {{#layer-{key}}}", "", f"[{title}]({key}/index.md): "
                  f"{_inline_rst(first, 'reference')}", ""]  # fmt: skip
        index += [*_names_table(placed[key], "reference"), ""]
        purpose = _inline_rst(layer_purpose(key), f"reference/{key}")
        purpose = re.sub(r"\n\nMay import: ([^\n]+?)\.?$", r"\n\nIt may import: \1.", purpose)
        page = [f"# {title}", "", f"`{PACKAGE}.{key}`: {purpose}", ""]
        page += ["## Public names", "", *_names_table(placed[key], f"reference/{key}"), ""]
        if key == "errors":  # the exceptions that live with their layers
            elsewhere = [(n, k) for k, ns in placed.items() if k != key for n in ns
                         if re.search(r"(Error|Warning)$", n)]  # fmt: skip
            if elsewhere:
                titles = dict(LAYERS)
                links = [f"[`{n}`](../{n}.md) ({titles[k].lower()})" for n, k in elsewhere]
                page += [f"Defined with the layer that raises them: {', '.join(links)}.", ""]
        pages[f"reference/{key}/index.md"] = "\n".join(page)
    if unplaced:
        index += ["## Not placed in a layer {#layer-none}", ""]
        index += [*_names_table([n for n, _ in unplaced], "reference"), ""]
    pages["reference/index.md"] = "\n".join(index)
    return pages


def _reference_nav() -> list:
    placed, unplaced = layers()
    nav: list = ["reference/index.md"]
    for key, title in LAYERS:
        nav.append({title: [f"reference/{key}/index.md"]
                    + [{n: f"reference/{n}.md"} for n in placed[key]]})  # fmt: skip
    if unplaced:
        nav.append({"Not placed": [{n: f"reference/{n}.md"} for n, _ in unplaced]})
    if EXTRA_OBJECTS:
        nav.append({"Supporting types": [
            {path.rsplit(".", 1)[-1]: f"reference/{_extra_uri(path)}"} for path in EXTRA_OBJECTS
        ]})  # fmt: skip
    return nav


# ---------------------------------------------------------------------------------------------
# nav


def configure(api: dict, docs_dir: str | Path | None = None) -> None:
    """Set this module's settings from mkdocs.yml's ``extra.api`` (``api``) and docs_dir."""
    global PACKAGE, INIT, ONLY_REFERENCE, DOCS_DIR, EXAMPLES, EXTRA_OBJECTS, SOURCE_URL, LAYERS
    global LAYER_OF
    PACKAGE = api.get("package", "qbss_pin")
    INIT = ROOT / api.get("src", "src") / PACKAGE / "__init__.py"
    EXAMPLES = ROOT / api.get("examples", "examples")
    EXTRA_OBJECTS = list(api.get("extra_objects", []))
    ONLY_REFERENCE = bool(api.get("only_reference", False))
    SOURCE_URL = api.get("source_url")
    LAYERS = [(str(k), str(v)) for item in api.get("layers", []) for k, v in dict(item).items()]
    LAYER_OF = {str(k): str(v) for k, v in dict(api.get("layer_of", {})).items()}
    if docs_dir is not None:
        DOCS_DIR = Path(docs_dir).resolve()


def on_config(config):
    """Read ``extra.api`` and expand the ``reference/`` and ``gallery/`` nav entries."""
    configure(config.extra.get("api", {}), config.docs_dir)

    def expand(items):
        out = []
        for item in items:
            if isinstance(item, dict):
                ((title, value),) = item.items()
                if value == "reference/" and LAYERS:
                    value = _reference_nav()
                elif value == "reference/":
                    value = [{name: f"reference/{name}.md"} for name in public_names()]
                    if EXTRA_OBJECTS:  # documented, not exported: a sub-section
                        value.append(
                            {
                                "Supporting types": [
                                    {path.rsplit(".", 1)[-1]: f"reference/{_extra_uri(path)}"}
                                    for path in EXTRA_OBJECTS
                                ]
                            }
                        )
                elif value == "gallery/":
                    value = [{_example_title(s)[0]: f"gallery/{s.stem}.md"} for s in examples()]
                elif isinstance(value, list):
                    value = expand(value)
                out.append({title: value})
            else:
                out.append(item)
        return out

    if config.nav:
        config.nav = expand(config.nav)
    return config


# ---------------------------------------------------------------------------------------------
# generated pages


def _extra_uri(path: str) -> str:
    return path.removeprefix(PACKAGE + ".") + ".md"  # e.g. arm_model.PlanarArm.md


def _prose(text: str) -> str:
    """An example's docstring as Markdown: command lines (``Run: ...``) as code."""
    lines = []
    for line in text.splitlines():
        if line.startswith("Run:"):
            lines.append(f"Run: `{line[len('Run:') :].strip()}`")
        else:
            lines.append(line)
    return "\n".join(lines)


def _gallery_page(script: Path, docs_dir: Path) -> str:
    title, rest = _example_title(script)
    lines = [f"# {title}", ""]
    if rest:
        lines += [_prose(rest), ""]
    figure = docs_dir / GALLERY_FIGURES / f"{script.stem}.png"
    if figure.exists():
        lines += [f"![Figure made by {script.name}](../{GALLERY_FIGURES}/{script.stem}.png)", ""]
    rel = script.relative_to(ROOT).as_posix()
    lines += [f'```python title="{rel}"', f'--8<-- "{rel}"', "```", ""]
    output = docs_dir / GALLERY_FIGURES / f"{script.stem}.txt"
    if output.exists():
        shown = output.relative_to(ROOT).as_posix()
        lines += ["What it printed:", "", "```text", f'--8<-- "{shown}"', "```", ""]
    return "\n".join(lines)


def on_files(files: Files, *, config) -> Files:
    """Add the generated pages: the home page, the API reference, the gallery."""
    docs_dir = Path(config.docs_dir)
    readme = ROOT / "README.md"
    pages = {}
    if not ONLY_REFERENCE:
        pages["index.md"] = rewrite_links(readme.read_text(encoding="utf-8"), readme)
    for name in public_names():
        pages[f"reference/{name}.md"] = f"::: {PACKAGE}.{name}\n"
    if LAYERS:
        pages.update(reference_pages())
    for path in EXTRA_OBJECTS:
        pages[f"reference/{_extra_uri(path)}"] = f"::: {path}\n"
    for script in [] if ONLY_REFERENCE else examples():
        pages[f"gallery/{script.stem}.md"] = _gallery_page(script, docs_dir)
    for src_uri, content in pages.items():
        if files.get_file_from_path(src_uri) is not None:
            raise RuntimeError(f"docs/{src_uri} exists but is generated by {__file__}")
        files.append(File.generated(config, src_uri, content=content))
    return files


# ---------------------------------------------------------------------------------------------
# links leaving docs/


def _map_outside(target: PurePosixPath, fragment: str) -> str | None:
    """Where a link to ``target`` (relative to the repository root, outside docs/) goes.

    Returns a path relative to docs/ (or an absolute URL), or None when unknown.
    """
    suffix = f"#{fragment}" if fragment else ""
    if target == PurePosixPath("README.md"):
        return "index.md" + suffix
    if target.parent == PurePosixPath("examples") and target.suffix == ".py":
        return f"gallery/{target.stem}.md" + suffix
    if target.suffix == ".py" or target.name in {"pyproject.toml", "LICENSE", "CHANGELOG.md"}:
        return f"{SOURCE_URL.rstrip('/')}/{target}" if SOURCE_URL else ""
    return None


def rewrite_links(markdown: str, source: Path, page_uri: str = "index.md") -> str:
    """Rewrite the relative links of ``source`` to work from the docs page ``page_uri``.

    ``source`` is a file anywhere in the repository; code fences are left alone.
    """
    docs_dir = DOCS_DIR
    page_dir = posixpath.dirname(page_uri)

    def fix(match: re.Match) -> str:
        head, url, tail = match.groups()
        if re.match(r"^[a-zA-Z][a-zA-Z0-9+.-]*:|^#|^/", url):  # scheme, anchor, absolute
            return match.group(0)
        path, _, fragment = url.partition("#")
        resolved = Path(os.path.normpath(source.parent / path))
        try:
            in_docs = resolved.relative_to(docs_dir).as_posix()
        except ValueError:
            in_docs = None
        if in_docs is not None:
            new = posixpath.relpath(in_docs, page_dir or ".") + (f"#{fragment}" if fragment else "")
        else:
            try:
                rel = PurePosixPath(resolved.relative_to(ROOT).as_posix())
            except ValueError:
                return match.group(0)  # outside the repository: let strict mode report it
            mapped = _map_outside(rel, fragment)
            if mapped is None:
                return match.group(0)  # unknown: strict mode reports it
            if mapped == "":
                text = head[head.index("[") + 1 : -2]
                log.info("%s: link to %s (not in the site) replaced by its text", source.name, rel)
                return text
            new = mapped if "://" in mapped else posixpath.relpath(mapped, page_dir or ".")
        return f"{head}{new}{tail}"

    out, in_fence = [], False
    for line in markdown.splitlines(keepends=True):
        if _FENCE.match(line.lstrip()):
            in_fence = not in_fence
        out.append(line if in_fence else _LINK.sub(fix, line))
    return "".join(out)


def on_page_markdown(markdown, *, page, config, files):
    """Rewrite a chapter's links that leave docs/ (see :func:`rewrite_links`)."""
    src = page.file.abs_src_path
    if page.file.generated_by or not src:
        return markdown  # generated pages are written with correct links
    return rewrite_links(markdown, Path(src), page.file.src_uri)
