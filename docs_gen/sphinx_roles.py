"""Griffe extension: turn Sphinx roles in docstrings into optional cross-references.

``:class:`DCMotor``` (or ``:meth:`~pkg.mod.C.f```, ``:func:``, ``:attr:``, ``:exc:`` ...) is
resolved in the docstring's scope with griffe (``DCMotor`` imported in the module ->
``qbss_pin.model.motor.DCMotor``) and replaced by an *optional* autorefs tag: a link when the
target is documented somewhere in the site, plain code otherwise. Without this the roles are
printed literally (":class:DCMotor") and no build warning says so. Optional means a target
that is not documented (a private helper, a type outside __all__) does not fail
``mkdocs build --strict``; the reference stays limited to the names we choose to document.

Load with ``extensions: [docs_gen/sphinx_roles.py]`` in the python handler's options (the path
is relative to the directory of mkdocs.yml).
"""

from __future__ import annotations

import html
import re

import griffe

_ROLE = re.compile(r":(?:py:)?(class|func|meth|attr|mod|obj|exc|data|const):`(~?)([^`<>]+?)`")


def _resolve(obj: griffe.Object, target: str) -> str:
    head, _, rest = target.partition(".")
    try:
        full = obj.resolve(head)
    except Exception:  # griffe.NameResolutionError, or an alias that cannot be followed
        return target
    return f"{full}.{rest}" if rest else full


def fix_roles(obj: griffe.Object, text: str) -> str:
    """``text`` with its Sphinx roles turned into optional cross-references."""

    def sub(m: re.Match) -> str:
        _role, tilde, target = m.groups()
        target = target.strip().removesuffix("()")
        shown = target.rsplit(".", 1)[-1] if tilde else target
        ident = html.escape(_resolve(obj, target), quote=True)
        return f'<autoref identifier="{ident}" optional><code>{html.escape(shown)}</code></autoref>'

    return _ROLE.sub(sub, text)


class SphinxRoles(griffe.Extension):
    """The griffe extension: rewrites the roles of every docstring it loads."""

    def on_object(self, *, obj: griffe.Object, **kwargs: object) -> None:
        """Rewrite ``obj``'s docstring."""
        if obj.docstring is not None and ":" in obj.docstring.value:
            obj.docstring.value = fix_roles(obj, obj.docstring.value)
