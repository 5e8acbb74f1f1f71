"""Edits of a URDF's own text that keep every other byte of it.

A calibrated URDF is the user's file with new numbers: the ``xyz``/``rpy``
attributes of some joint ``<origin>`` elements, and a few fixed links added at
the end of ``<robot>``, each after a comment saying why. The file is parsed
with lxml (comments kept) and the edits are made on that tree; the text is then
written by splicing the same edits into the original characters, so that the
formatting, the attribute order and quotes, comments, unknown tags,
namespaces, the XML declaration and what precedes ``<robot>`` (a licence
header) stay as they were. The spliced text is parsed again and compared,
element by element, with the edited tree; should they ever differ (a file this
splicer does not understand), the edited tree itself is serialised instead,
which still keeps every element, attribute and comment.
"""

from __future__ import annotations

import copy
import logging
import re
from dataclasses import dataclass
from typing import Sequence
from xml.sax.saxutils import escape, quoteattr

from lxml import etree

log = logging.getLogger(__name__)

_PARSER = dict(remove_comments=False, remove_blank_text=False, resolve_entities=False, no_network=True)
_OPAQUE = re.compile(r"<!--.*?-->|<!\[CDATA\[.*?\]\]>|<\?.*?\?>|<!DOCTYPE(?:[^\[>]|\[.*?\])*>", re.S)
"""Text where a ``<tag`` is not a start tag: comments, CDATA, processing instructions, the DOCTYPE."""
_ATTRIBUTE = re.compile(r"""(\s+)([^\s=/>]+)(\s*=\s*)("[^"]*"|'[^']*')""")
_TAG_END = re.compile(r"\s*/?>")
_TAG_NAME = re.compile(r"<[^\s/>]+")


@dataclass(frozen=True)
class OriginEdit:
    """New values of one joint's ``<origin>``.

    Attributes:
        joint: The URDF joint name.
        xyz: (3,) new translation [m], or None to keep the attribute as written.
        rpy: (3,) new roll, pitch, yaw [rad], or None to keep it.
    """

    joint: str
    xyz: tuple[float, float, float] | None = None
    rpy: tuple[float, float, float] | None = None

    def attributes(self) -> dict[str, str]:
        """``{attribute: text}`` of the new values, written with ``repr`` so that they read back exactly."""
        return {name: numbers(values) for name, values in (("xyz", self.xyz), ("rpy", self.rpy)) if values is not None}


@dataclass(frozen=True)
class AddedLink:
    """A link fixed to an existing one, added at the end of ``<robot>``.

    Attributes:
        name: The new link; its joint is ``<name>_joint``.
        parent: The link it is fixed to.
        xyz: (3,) its placement in ``parent`` [m].
        rpy: (3,) its orientation in ``parent`` (URDF roll, pitch, yaw) [rad].
        comment: The text of the XML comment written before it.
    """

    name: str
    parent: str
    xyz: tuple[float, float, float]
    rpy: tuple[float, float, float]
    comment: str


def numbers(values) -> str:
    """Space-separated ``repr`` of floats: the shortest text that reads back to the same double."""
    return " ".join(repr(float(v)) for v in values)


def edit_urdf(source: bytes, origins: Sequence[OriginEdit] = (), added: Sequence[AddedLink] = ()) -> str:
    """The URDF text ``source`` with ``origins`` changed and ``added`` links appended, every other byte kept.

    Args:
        source: The URDF file's bytes (UTF-8).
        origins: The origins to change; a joint without ``<origin>`` gets one.
        added: Links to append, each with its fixed joint and a comment before it.

    Raises:
        KeyError: a joint of ``origins`` that the URDF does not have.
        ValueError: an added link whose name the URDF already uses.
    """
    root = etree.fromstring(source, etree.XMLParser(**_PARSER))
    edited = _edited_tree(root, origins, added)
    try:
        text = source.decode("utf-8")
    except UnicodeDecodeError:
        return _serialised(edited)
    spliced = _splice(text, root, origins, added)
    if spliced is not None and _same_elements(etree.fromstring(spliced.encode("utf-8"), etree.XMLParser(**_PARSER)), edited):
        return spliced
    log.warning("the URDF's text could not be edited in place; it is written from its parsed tree (every element, "
                "attribute and comment kept, the layout normalised).")
    return _serialised(edited)


# ------------------------------------------------------------------ the tree
def _joint(root, name: str):
    for element in root.findall("joint"):
        if element.get("name") == name:
            return element
    raise KeyError(name)


def _edited_tree(root, origins: Sequence[OriginEdit], added: Sequence[AddedLink]):
    """A copy of ``root`` with the edits applied through lxml (the reference the spliced text is checked against)."""
    tree = copy.deepcopy(root)
    for edit in origins:
        joint = _joint(tree, edit.joint)
        origin = joint.find("origin")
        if origin is None:
            origin = etree.Element("origin")
            joint.insert(0, origin)
        for key, value in edit.attributes().items():
            origin.set(key, value)
    names = {link.get("name") for link in tree.findall("link")} | {j.get("name") for j in tree.findall("joint")}
    for link in added:
        if link.name in names or f"{link.name}_joint" in names:
            raise ValueError(f"the URDF already has a link or joint named '{link.name}'")
        names |= {link.name, f"{link.name}_joint"}
        tree.append(etree.Comment(_comment(link)))
        etree.SubElement(tree, "link", name=link.name)
        joint = etree.SubElement(tree, "joint", name=f"{link.name}_joint", type="fixed")
        etree.SubElement(joint, "parent", link=link.parent)
        etree.SubElement(joint, "child", link=link.name)
        etree.SubElement(joint, "origin", xyz=numbers(link.xyz), rpy=numbers(link.rpy))
    return tree


def _serialised(tree) -> str:
    return etree.tostring(tree.getroottree(), xml_declaration=True, encoding="utf-8").decode("utf-8")


def _same_elements(a, b) -> bool:
    """The same elements (tags, attributes, in document order) and the same comments."""
    def items(root):
        return [(e.tag, sorted(e.items())) if isinstance(e.tag, str) else (None, e.text) for e in root.iter()]

    return items(a) == items(b)


# ------------------------------------------------------------------ the text
def _start_tags(text: str, tag: str) -> list[int]:
    """Offsets of every ``<tag`` start tag, in document order (not those in comments, CDATA, PIs)."""
    opaque = [m.span() for m in _OPAQUE.finditer(text)]
    starts, k = [], 0
    for m in re.finditer(rf"<{re.escape(tag)}(?=[\s/>])", text):
        while k < len(opaque) and opaque[k][1] <= m.start():
            k += 1
        if k < len(opaque) and opaque[k][0] <= m.start():
            continue
        starts.append(m.start())
    return starts


def _tag_span(text: str, start: int) -> tuple[int, int, list[re.Match]] | None:
    """``(end of the attributes, end of the tag, attribute matches)`` of the start tag at ``start``."""
    pos = _TAG_NAME.match(text, start).end()
    attributes = []
    while (m := _ATTRIBUTE.match(text, pos)) is not None:
        attributes.append(m)
        pos = m.end()
    end = _TAG_END.match(text, pos)
    return None if end is None else (pos, end.end(), attributes)


def _splice(text: str, root, origins: Sequence[OriginEdit], added: Sequence[AddedLink]) -> str | None:
    """The text with the edits spliced in, or None when its start tags do not match the tree's elements."""
    origin_elements, joint_elements = list(root.iter("origin")), list(root.iter("joint"))
    origin_starts, joint_starts = _start_tags(text, "origin"), _start_tags(text, "joint")
    if len(origin_starts) != len(origin_elements) or len(joint_starts) != len(joint_elements):
        return None
    changes: list[tuple[int, int, str]] = []  # (start, end, replacement), non-overlapping
    for edit in origins:
        joint = _joint(root, edit.joint)
        origin = joint.find("origin")
        if origin is None:
            span = _tag_span(text, joint_starts[joint_elements.index(joint)])
            if span is None:
                return None
            indent = _child_indent(joint, root)
            attrs = "".join(f" {k}={quoteattr(v)}" for k, v in edit.attributes().items())
            changes.append((span[1], span[1], f"\n{indent}<origin{attrs}/>"))
            continue
        span = _tag_span(text, origin_starts[origin_elements.index(origin)])
        if span is None:
            return None
        changes += _attribute_changes(text, span, edit.attributes())
    if added:
        end = _root_end(text)
        if end is None:
            return None
        line_start = text.rfind("\n", 0, end) + 1
        if text[line_start:end].strip():  # </robot> shares its line with other content
            changes.append((end, end, "\n" + _added_text(root, added)))
        else:
            changes.append((line_start, line_start, _added_text(root, added)))
    for start, stop, replacement in sorted(changes, reverse=True):
        text = text[:start] + replacement + text[stop:]
    return text


def _attribute_changes(text: str, span, values: dict[str, str]) -> list[tuple[int, int, str]]:
    """Value replacements inside one start tag, in its own quotes; a missing attribute goes after the last one."""
    attrs_end, _, attributes = span
    changes, seen = [], set()
    for m in attributes:
        name = m.group(2)
        if name in values:
            quote = m.group(4)[0]
            value = escape(values[name], {'"': "&quot;"} if quote == '"' else {"'": "&apos;"})
            changes.append((m.start(4), m.end(4), f"{quote}{value}{quote}"))
            seen.add(name)
    missing = "".join(f" {k}={quoteattr(v)}" for k, v in values.items() if k not in seen)
    if missing:
        changes.append((attrs_end, attrs_end, missing))
    return changes


def _root_end(text: str) -> int | None:
    """Offset of the ``</robot>`` end tag (the last one outside comments)."""
    ends = [m.start() for m in re.finditer(r"</robot\s*>", text)]
    opaque = [m.span() for m in _OPAQUE.finditer(text)]
    ends = [e for e in ends if not any(a <= e < b for a, b in opaque)]
    return ends[-1] if ends else None


def _child_indent(element, root) -> str:
    """The indentation of ``element``'s children as written, or one step more than its own."""
    if element.text and "\n" in element.text and not element.text.strip():
        return element.text.rsplit("\n", 1)[1]
    return _indent_of(root) * 2


def _indent_of(root) -> str:
    """The indentation of ``<robot>``'s children as written (two spaces when the file has none)."""
    text = root.text or ""
    if "\n" in text and not text.strip():
        return text.rsplit("\n", 1)[1] or "  "
    return "  "


def _added_text(root, added: Sequence[AddedLink]) -> str:
    """The added links as whole lines of text, indented like the file's other children of ``<robot>``."""
    one = _indent_of(root)
    lines = []
    for link in added:
        lines += [f"{one}<!--{_comment(link)}-->",
                  f"{one}<link name={quoteattr(link.name)}/>",
                  f"{one}<joint name={quoteattr(link.name + '_joint')} type=\"fixed\">",
                  f"{one}{one}<parent link={quoteattr(link.parent)}/>",
                  f"{one}{one}<child link={quoteattr(link.name)}/>",
                  f"{one}{one}<origin xyz=\"{numbers(link.xyz)}\" rpy=\"{numbers(link.rpy)}\"/>",
                  f"{one}</joint>"]
    return "\n".join(lines) + "\n"


def _comment(link: AddedLink) -> str:
    """The comment's text as written (XML forbids ``--`` inside a comment)."""
    return f" {link.comment.replace('--', '- -')} "
