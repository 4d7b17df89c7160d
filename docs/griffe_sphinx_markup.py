"""A Griffe extension for the API reference: the docstrings' reST inline markup as Markdown.

The toolbox's docstrings are NumPy-style (``Parameters``, ``Returns``, ``Examples`` sections,
which mkdocstrings parses with ``docstring_style: numpy``) whose text is Markdown-compatible
(double-backtick code, ``*emphasis*``, lists, indented blocks) except for two pieces of reST:

* Sphinx roles, ``:func:`ems.dp.solve```, ``:class:`~models.Battery```, ``:meth:`solve```:
  turned into a cross-reference to the object where Griffe can resolve the name from the
  docstring's scope, shown as code (``~`` keeps the last component, as Sphinx does). The
  reference is *optional*: a target the site does not render (a private helper) stays plain
  code instead of a broken link or a warning;
* a paragraph ending in ``::`` before a literal block: the block is already an indented
  code block in Markdown, so ``::`` becomes ``:`` (a ``::`` alone on its line is dropped).

Two section titles of the toolbox are not NumPy's: ``Settings`` (a strategy's keyword
settings, ``name : type`` and an indented description, like ``Parameters``) and
``Controls`` (a topology's control names). Their items become a Markdown list (as Markdown
they would run together into one paragraph).

Some ``Attributes`` sections put the description where NumPy has the type
(``dt_s : integration step [s].``); such an item (its text has a unit in brackets, a
parenthesis or "the", or ends with a full stop: no type does) gets its text as the
description, so that it is not shown as a type.

Only the docstrings Griffe hands to mkdocstrings change; the source files are untouched.
"""
from __future__ import annotations

import html
import re

import griffe

ROLE = re.compile(r":(?:py:)?(?:func|meth|class|mod|attr|data|obj|exc|const|ref|doc):`(?P<target>[^`]+)`")
LITERAL_MARK = re.compile(r"(?<=\S)::[ \t]*$", re.M)
LONE_MARK = re.compile(r"^[ \t]*::[ \t]*\n", re.M)
TOP_LEVEL = ("cycles", "models", "ems")
LIST_SECTIONS = ("Settings", "Controls")
PROSE = re.compile(r"[\[(]|\bthe\b|\.$")


def _resolve(obj: griffe.Object, name: str) -> str | None:
    """Full path of ``name`` (maybe dotted) seen from ``obj``'s scope, or None."""
    if name.split(".")[0] in TOP_LEVEL:
        return name
    first, _, rest = name.partition(".")
    for scope in (obj, obj.module):
        try:
            path = scope.resolve(first)
        except (griffe.NameResolutionError, AttributeError, KeyError, ValueError):
            continue
        if path:
            return f"{path}.{rest}" if rest else path
    return None


def _canonical(loader: griffe.GriffeLoader, path: str) -> str:
    """The path where the object ``path`` is defined (``models.topologies.Powertrain`` ->
    ``models.topologies.base.Powertrain``): the site renders it there or registers it there,
    whatever public name it is rendered under; ``path`` itself where Griffe cannot follow it."""
    try:
        return loader.modules_collection[path].canonical_path
    except (KeyError, ValueError, AttributeError, griffe.AliasResolutionError, griffe.CyclicAliasError):
        return path


def _role(obj: griffe.Object, loader: griffe.GriffeLoader, match: re.Match) -> str:
    target = match["target"].strip()
    if "<" in target and target.endswith(">"):  # :func:`title <target>`
        title, target = (s.strip() for s in target[:-1].split("<", 1))
    else:
        title = None
    short = target.startswith("~")
    target = target.lstrip("~!.").removesuffix("()")
    if title is None:
        title = target.rsplit(".", 1)[-1] if short else target
    code = f"<code>{html.escape(title)}</code>"
    path = _resolve(obj, target)
    if path is None:
        return code
    path = _canonical(loader, path)
    return f'<autoref identifier="{html.escape(path, quote=True)}" optional>{code}</autoref>'


def _indent(line: str) -> int:
    return len(line) - len(line.lstrip())


def _list_section(title: str, lines: list[str]) -> list[str]:
    """The items of a ``Settings`` or ``Controls`` section (``term : rest`` at the section's
    indentation, then indented lines) as a Markdown list; the other lines as they are."""
    out = [f"**{title}:**", ""]
    base = _indent(next((x for x in lines if x.strip()), ""))
    for line in lines:
        if line.strip() and _indent(line) == base and " : " in line:
            term, rest = (x.strip() for x in line.split(" : ", 1))
            if title == "Settings":
                names = ", ".join(f"`{n.strip()}`" for n in term.split(","))
                out.append(f"- **{names}**: {rest}" if rest.endswith(".") else f"- **{names}** ({rest}):")
            else:
                out.append(f"- **{term}**: {rest}")
        elif line.strip() and _indent(line) > base and out[-1].startswith(("- ", "  ")):
            out.append("  " + line.strip())
        else:
            out.append(line)
    return out


def _list_sections(text: str) -> str:
    """Every ``Settings`` / ``Controls`` section of ``text`` as a list (module docstring); a
    section ends at a blank line followed by a line at or left of its indentation that is no
    item, or at the next underlined title."""
    lines = text.split("\n")
    out: list[str] = []
    i = 0
    while i < len(lines):
        title = lines[i].strip()
        underline = lines[i + 1].strip() if i + 1 < len(lines) else ""
        if title not in LIST_SECTIONS or not underline or set(underline) != {"-"}:
            out.append(lines[i])
            i += 1
            continue
        j, body = i + 2, []
        base = _indent(lines[i])
        while j < len(lines):
            line = lines[j]
            nxt = lines[j + 1].strip() if j + 1 < len(lines) else ""
            if line.strip() and nxt and set(nxt) == {"-"}:
                break  # the next section's title
            if line.strip() and _indent(line) <= base and " : " not in line and body and not body[-1].strip():
                break  # prose after the items
            body.append(line)
            j += 1
        out.extend(_list_section(title, body))
        i = j
    return "\n".join(out)


def _attribute_texts(text: str) -> str:
    """``name : text`` items of ``Attributes`` sections whose text is a description, not a
    type, as ``name`` with the text indented below it (module docstring)."""
    lines = text.split("\n")
    out: list[str] = []
    base = None  # the indentation of the items while inside an Attributes section
    for i, line in enumerate(lines):
        nxt = lines[i + 1].strip() if i + 1 < len(lines) else ""
        if nxt and set(nxt) == {"-"} and line.strip():  # a section title
            base = _indent(line) if line.strip() == "Attributes" else None
        elif base is not None and line.strip() and _indent(line) < base:
            base = None
        if base is not None and line.strip() and _indent(line) == base and " : " in line:
            term, rest = line.split(" : ", 1)
            if PROSE.search(rest.strip()):
                out.extend([term.rstrip(), " " * (base + 4) + rest.strip()])
                continue
        out.append(line)
    return "\n".join(out)


def markdown(obj: griffe.Object, loader: griffe.GriffeLoader, text: str) -> str:
    """``text`` (a docstring of ``obj``) with its reST roles and ``::`` markers as Markdown,
    its ``Settings`` and ``Controls`` sections as lists, descriptions of ``Attributes`` items
    where they were written as types."""
    text = _list_sections(_attribute_texts(text))
    text = ROLE.sub(lambda m: _role(obj, loader, m), text)
    text = LONE_MARK.sub("", text)
    return LITERAL_MARK.sub(":", text)


class SphinxMarkup(griffe.Extension):
    """Rewrite every docstring of the toolbox's packages (module docstring).

    A docstring of ``ems`` names objects of ``models`` and ``cycles``: when the first of the
    three is loaded, the others are loaded too, and all three are rewritten once they are
    all there (so that a name can be followed to where it is defined, :func:`_canonical`).
    """

    def __init__(self) -> None:
        super().__init__()
        self._loading = False
        self._done: set[str] = set()

    def on_package(self, *, pkg: griffe.Module, loader: griffe.GriffeLoader, **kwargs) -> None:
        if self._loading or pkg.name not in TOP_LEVEL:
            return
        self._loading = True
        try:
            for name in TOP_LEVEL:
                if name not in loader.modules_collection:
                    loader.load(name)
        finally:
            self._loading = False
        for name in TOP_LEVEL:
            if name in self._done or name not in loader.modules_collection:
                continue
            self._done.add(name)
            self._rewrite(loader.modules_collection[name], loader)

    @staticmethod
    def _rewrite(pkg: griffe.Module, loader: griffe.GriffeLoader) -> None:
        seen: set[int] = set()
        stack: list[griffe.Object] = [pkg]
        while stack:
            obj = stack.pop()
            if id(obj) in seen:
                continue
            seen.add(id(obj))
            if obj.docstring is not None:
                obj.docstring.value = markdown(obj, loader, obj.docstring.value)
            stack.extend(m for m in obj.members.values() if not m.is_alias)
