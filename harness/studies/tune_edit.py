"""The tuned MJCF as an edit of the user's own text (``harness tune``): the file's
``<option>`` and its equalities' ``solref``/``solimp`` set as explicit attributes on the
elements concerned, every other byte of the file kept (comments, layout, ``<default>``
classes, ``<include>``s). Never a rewrite through ``MjSpec.to_xml``, which would drop the
comments, expand the defaults and change numbers' spelling.

The edit is textual on purpose: a start tag's attributes are replaced in place (or
appended before its ``>``), an absent ``<option/>`` is inserted after the ``<mujoco>``
start tag. An equality is found by its name, or by its place among the file's equality
elements when it has none; an equality the main file does not hold (an ``<include>``d
file's) is refused in one line, since the edit writes one file.
"""

from __future__ import annotations

import difflib
import re
from dataclasses import dataclass
from typing import Mapping

from reduced_model.errors import ArgumentError

__all__ = ["EQUALITY_TAGS", "edit_mjcf", "format_number", "mjcf_diff", "TuneEditError"]

#: The children of <equality> MuJoCo reads (each one equality row-group, in order).
EQUALITY_TAGS = ("connect", "weld", "joint", "tendon", "flex", "flexvert", "flexstrain",
                 "distance")

_SKIP = re.compile(r"<!--.*?-->|<!\[CDATA\[.*?\]\]>|<\?.*?\?>|<!DOCTYPE[^>]*>", re.S)
_TAG = re.compile(r"<(/?)([A-Za-z_][\w.:-]*)((?:\s+[\w.:-]+\s*=\s*(?:\"[^\"]*\"|'[^']*'))*)"
                  r"\s*(/?)>", re.S)
_ATTR = re.compile(r"(\s+)([\w.:-]+)(\s*=\s*)(\"[^\"]*\"|'[^']*')", re.S)


class TuneEditError(ArgumentError):
    default_argument = "mjcf"


@dataclass(frozen=True)
class _Tag:
    name: str
    start: int          # offset of '<'
    attrs_end: int      # offset just after the last attribute (before optional space, '/', '>')
    end: int            # offset just after '>'
    closing: bool
    empty: bool
    attrs: str


def format_number(value: float) -> str:
    """The shortest text that reads back as `value` (``0.004``, ``1e-10``)."""
    text = repr(float(value))
    return text[:-2] if text.endswith(".0") else text


def _tags(text: str):
    """The tags of `text` in order, comments, CDATA and processing instructions skipped."""
    pos = 0
    skips = [(m.start(), m.end()) for m in _SKIP.finditer(text)]
    k = 0
    for m in _TAG.finditer(text):
        while k < len(skips) and skips[k][1] <= m.start():
            k += 1
        if k < len(skips) and skips[k][0] <= m.start() < skips[k][1]:
            continue
        if m.start() < pos:
            continue
        pos = m.end()
        yield _Tag(m.group(2), m.start(), m.end(3), m.end(), bool(m.group(1)),
                   bool(m.group(4)), m.group(3))


def _attributes(attrs: str) -> dict[str, str]:
    return {m.group(2): m.group(4)[1:-1] for m in _ATTR.finditer(attrs)}


def _set_attributes(text: str, tag: _Tag, values: Mapping[str, str]) -> str:
    """`tag`'s start tag in `text` with `values` set: an existing attribute's value replaced
    in place (its quotes kept), a new one appended after the last."""
    attrs = tag.attrs
    rest = dict(values)

    def replace(m):
        name = m.group(2)
        if name not in rest:
            return m.group(0)
        quote = m.group(4)[0]
        return f"{m.group(1)}{name}{m.group(3)}{quote}{rest.pop(name)}{quote}"
    attrs = _ATTR.sub(replace, attrs)
    attrs += "".join(f' {k}="{v}"' for k, v in rest.items())
    begin = tag.start + 1 + len(tag.name)
    return text[:begin] + attrs + text[tag.attrs_end:]


def edit_mjcf(text: str, option: Mapping[str, str],
              equalities: Mapping[int, Mapping[str, str]], names: list[str]) -> str:
    """`text` with the `<option>` attributes `option` set (name -> its text) and, for each
    equality index k in `equalities`, its element's attributes set; `names` are the
    compiled model's equality names by index ('' for an unnamed one). Raises
    :class:`TuneEditError` when an equality is not in this text."""
    tags = list(_tags(text))
    stack: list[str] = []
    found: list[_Tag] = []
    option_tag = mujoco_tag = None
    for tag in tags:
        if tag.closing:
            if stack and stack[-1] == tag.name:
                stack.pop()
            continue
        if tag.name == "mujoco" and not stack and mujoco_tag is None:
            mujoco_tag = tag
        if tag.name == "option" and stack == ["mujoco"] and option_tag is None:
            option_tag = tag
        if stack and stack[-1] == "equality" and tag.name in EQUALITY_TAGS:
            found.append(tag)
        if not tag.empty:
            stack.append(tag.name)
    if mujoco_tag is None:
        raise TuneEditError("no <mujoco> element in the file's text")
    by_name = {}
    for tag in found:
        name = _attributes(tag.attrs).get("name")
        if name:
            by_name[name] = tag
    targets: list[tuple[_Tag, Mapping[str, str]]] = []
    for k, values in equalities.items():
        name = names[k] if k < len(names) else ""
        if name:
            tag = by_name.get(name)
        else:
            tag = found[k] if len(found) == len(names) and k < len(found) else None
        if tag is None:
            raise TuneEditError(
                f"equality {name or f'#{k}'!r} is not written in this file's text (an "
                "<include>d file's?): tune edits one file; move it into the main file")
        targets.append((tag, values))
    edits: list[tuple[_Tag | None, Mapping[str, str]]] = list(targets)
    if option:
        edits.append((option_tag, option))
    # Apply from the end of the text so that earlier offsets stay valid.
    out = text
    for tag, values in sorted(edits, key=lambda e: -(e[0].start if e[0] else mujoco_tag.end)):
        if tag is None:
            attrs = "".join(f' {k}="{v}"' for k, v in values.items())
            line_start = text.rfind("\n", 0, mujoco_tag.start) + 1
            indent = re.match(r"[ \t]*", text[line_start:]).group(0) + "  "
            out = out[:mujoco_tag.end] + f"\n{indent}<option{attrs}/>" + out[mujoco_tag.end:]
        else:
            out = _set_attributes(out, tag, values)
    return out


def mjcf_diff(before: str, after: str, name_before: str, name_after: str) -> str:
    """A unified diff of the two texts (what the tuned file changed)."""
    return "".join(difflib.unified_diff(before.splitlines(keepends=True),
                                        after.splitlines(keepends=True),
                                        fromfile=name_before, tofile=name_after))
