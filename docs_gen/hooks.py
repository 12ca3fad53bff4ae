"""MkDocs hooks: generate the home, API reference and gallery pages; fix links that leave docs/.

Loaded by ``hooks: [docs_gen/hooks.py]`` in mkdocs.yml (plain MkDocs >= 1.6, no plugin).
Nothing is written to docs/: generated pages exist only inside the build.

- ``index.md``: README.md, its links rewritten from the repository root to docs/.
- ``reference/<Name>.md``: one page per name in ``PACKAGE.__all__`` with ``::: PACKAGE.<Name>``.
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
# nav


def on_config(config):
    """Read ``extra.api`` and expand the ``reference/`` and ``gallery/`` nav entries."""
    global PACKAGE, INIT, ONLY_REFERENCE, DOCS_DIR, EXAMPLES, EXTRA_OBJECTS, SOURCE_URL
    api = config.extra.get("api", {})
    PACKAGE = api.get("package", "qbss_pin")
    INIT = ROOT / api.get("src", "src") / PACKAGE / "__init__.py"
    EXAMPLES = ROOT / api.get("examples", "examples")
    EXTRA_OBJECTS = list(api.get("extra_objects", []))
    ONLY_REFERENCE = bool(api.get("only_reference", False))
    SOURCE_URL = api.get("source_url")
    DOCS_DIR = Path(config.docs_dir).resolve()

    def expand(items):
        out = []
        for item in items:
            if isinstance(item, dict):
                ((title, value),) = item.items()
                if value == "reference/":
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
