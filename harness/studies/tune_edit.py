"""The tuned MJCF as an edit of the user's own text (``harness tune``): the file's
``<option>`` and its equalities' ``solref``/``solimp`` set as explicit attributes on the
elements concerned, every other byte of the file kept (comments, layout, ``<default>``
classes, ``<include>``s). Never a rewrite through ``MjSpec.to_xml``, which would drop the
comments, expand the defaults and change numbers' spelling.

The edit is textual on purpose: a start tag's attributes are replaced in place (or
appended before its ``>``), an absent ``<option/>`` is inserted after the ``<mujoco>``
start tag. An equality is found by its name, or by its place among the model's equality
elements when it has none.

Settings held in an ``<include>``d file (:func:`edit_mjcf_files`) are edited in a copy of
that file, ``<stem>.tuned.xml`` beside the tuned main file, and the ``file`` attribute of
the ``<include>`` that names it is pointed at the copy; a nested include's chain of
including files is copied alike. MuJoCo resolves every include path, nested ones too,
relative to the directory of the *main* file (XMLreference.rst, ``include``), so each
rewritten path is relative to the tuned main file's directory. A copy that would overwrite
one of the model's files, or two copies of one name, is refused in one line naming the
file.
"""

from __future__ import annotations

import difflib
import os
import re
from dataclasses import dataclass
from pathlib import Path
from typing import Mapping
from xml.sax.saxutils import unescape

from reduced_model.errors import ArgumentError

__all__ = ["EQUALITY_TAGS", "EditedFile", "edit_mjcf", "edit_mjcf_files", "format_number",
           "mjcf_diff", "model_texts", "read_exact", "TuneEditError"]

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
    """The start tag's attributes, their values entity-decoded as the XML parser MuJoCo
    uses decodes them (``name="p&gt;q"`` is the equality ``p>q``)."""
    return {m.group(2): _unescape(m.group(4)[1:-1]) for m in _ATTR.finditer(attrs)}


def _unescape(value: str) -> str:
    value = unescape(value, {"&quot;": '"', "&apos;": "'"})
    return re.sub(r"&#(x[0-9A-Fa-f]+|[0-9]+);",
                  lambda m: chr(int(m.group(1)[1:], 16) if m.group(1)[0] == "x"
                                else int(m.group(1))), value)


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
    compiled model's equality names by index ('' for an unnamed one). One file's text, its
    ``<include>``s not followed (:func:`edit_mjcf_files` follows them). Raises
    :class:`TuneEditError` when an equality is not in this text."""
    files = {Path("<text>"): _File(Path("<text>"), text, None)}
    return _apply(files, Path("<text>"), option, equalities, names, None)[Path("<text>")]


@dataclass(frozen=True)
class EditedFile:
    """One file the tuned model writes: `source` the original, `target` where the edited
    text goes, `before`/`after` the texts."""
    source: Path
    target: Path
    before: str
    after: str

    @property
    def changed(self) -> bool:
        return self.before != self.after


class _File:
    """One file of the model, its events in order: ("option"|"equality", tag) for the
    elements tune may edit, ("include", tag, resolved path) for an include."""

    def __init__(self, path: Path, text: str, base: list[str] | None, root: Path | None = None):
        self.path, self.text = path, text
        self.mujoco: _Tag | None = None
        self.events: list[tuple] = []
        stack: list[str] = []
        for tag in _tags(text):
            if tag.closing:
                if stack and stack[-1] == tag.name:
                    stack.pop()
                continue
            # An included file's root is removed by MuJoCo's parser: its children sit
            # where the <include> was.
            where = stack if base is None else base + stack[1:]
            if not stack and self.mujoco is None and (tag.name == "mujoco" or base is not None):
                self.mujoco = tag
            if stack:
                if tag.name == "option" and where == ["mujoco"]:
                    self.events.append(("option", tag))
                elif where and where[-1] == "equality" and tag.name in EQUALITY_TAGS:
                    self.events.append(("equality", tag))
                elif tag.name == "include" and root is not None:
                    name = _attributes(tag.attrs).get("file")
                    if not name:
                        raise TuneEditError(f"{path}: an <include> without a file attribute")
                    self.events.append(("include", tag, root / name, list(where)))
            if not tag.empty:
                stack.append(tag.name)
        if self.mujoco is None:
            raise TuneEditError(f"{path}: no <mujoco> element in the file's text"
                                if base is None else f"{path}: no top-level element")


def _read_tree(main: Path) -> dict[Path, _File]:
    """The model's files, the main one first, each included file once (resolved against
    the main file's directory, as MuJoCo resolves them)."""
    root = main.parent
    files: dict[Path, _File] = {}

    def read(path: Path, base):
        key = path.resolve()
        if key in files:
            raise TuneEditError(f"{path}: included twice (MuJoCo allows a file once)")
        try:
            # newline="": the text as its bytes have it (a CRLF file stays CRLF).
            text = read_exact(path)
        except OSError as exc:
            raise TuneEditError(f"{path}: cannot read the included file "
                                f"({exc.strerror or exc})") from None
        f = _File(path, text, base, root)
        files[key] = f
        for ev in f.events:
            if ev[0] == "include":
                read(ev[2], ev[3])
    read(main, None)
    return files


def read_exact(path: Path) -> str:
    """The file's text with its line ends as its bytes have them (no newline translation:
    a CRLF file stays CRLF when the edit is written back with ``newline=""``)."""
    with open(path, encoding="utf-8", newline="") as fh:
        return fh.read()


def model_texts(main: str | Path) -> list[str]:
    """The texts of the model's files, the main one first, then its included files in
    the order they are read (a file whose includes cannot be followed: its own text)."""
    try:
        return [f.text for f in _read_tree(Path(main)).values()]
    except TuneEditError:
        return [read_exact(Path(main))]


def _expanded(files: dict[Path, _File], key: Path):
    """(file key, event) of the model in MuJoCo's order: each include expanded in place."""
    for ev in files[key].events:
        if ev[0] == "include":
            yield from _expanded(files, ev[2].resolve())
        else:
            yield key, ev


def _apply(files: dict[Path, _File], main: Path, option, equalities, names,
           include_paths: Mapping[Path, Mapping[int, str]] | None) -> dict[Path, str]:
    """Each file's edited text (keys as `files`'): the option set on the model's last
    top-level <option> (the one MuJoCo reads last), or a new one after the main file's
    <mujoco>; the equalities' attributes; `include_paths` file -> {include tag start: new
    file attribute}."""
    order = list(_expanded(files, main))
    found = [(k, ev[1]) for k, ev in order if ev[0] == "equality"]
    options = [(k, ev[1]) for k, ev in order if ev[0] == "option"]
    by_name = {}
    for k, tag in found:
        name = _attributes(tag.attrs).get("name")
        if name:
            by_name[name] = (k, tag)
    edits: dict[Path, list] = {k: [] for k in files}
    for j, values in equalities.items():
        name = names[j] if j < len(names) else ""
        if name:
            hit = by_name.get(name)
        else:
            hit = found[j] if len(found) == len(names) and j < len(found) else None
        if hit is None:
            raise TuneEditError(
                f"equality {name or f'#{j}'!r} is not written in the model's text (neither "
                "the file nor its <include>d files hold it as an element)")
        edits[hit[0]].append((hit[1], values))
    if option:
        if options:
            edits[options[-1][0]].append((options[-1][1], option))
        else:
            edits[main].append((None, option))
    for k, changes in (include_paths or {}).items():
        for ev in files[k].events:
            if ev[0] == "include" and ev[1].start in changes:
                edits[k].append((ev[1], {"file": changes[ev[1].start]}))
    out = {}
    for k, f in files.items():
        text = f.text
        mujoco_tag = f.mujoco
        # Apply from the end of the text so that earlier offsets stay valid.
        for tag, values in sorted(edits[k], key=lambda e: -(e[0].start if e[0]
                                                             else mujoco_tag.end)):
            if tag is None:
                attrs = "".join(f' {a}="{v}"' for a, v in values.items())
                line_start = f.text.rfind("\n", 0, mujoco_tag.start) + 1
                indent = re.match(r"[ \t]*", f.text[line_start:]).group(0) + "  "
                eol = "\r\n" if "\r\n" in f.text else "\n"      # the file's own line ends
                text = text[:mujoco_tag.end] + f"{eol}{indent}<option{attrs}/>" + text[mujoco_tag.end:]
            else:
                text = _set_attributes(text, tag, values)
        out[k] = text
    return out


def edit_mjcf_files(main: str | Path, target: str | Path, option: Mapping[str, str],
                    equalities: Mapping[int, Mapping[str, str]],
                    names: list[str]) -> list[EditedFile]:
    """The files the tuned model writes, the main one (to `target`) first: :func:`edit_mjcf`
    over the model's files, its ``<include>``s followed. An included file that holds an
    edit is written as ``<stem>.tuned.xml`` in `target`'s directory, and every file that
    includes it (up to the main one) is written too, its ``<include file=...>`` pointed at
    the copy; with `target` in another directory than `main`, the written files' other
    includes are pointed back at the originals. Nothing is written here."""
    main, target = Path(main), Path(target)
    files = _read_tree(main)
    key = main.resolve()
    plain = _apply(files, key, option, equalities, names, None)
    parent = {}
    for k, f in files.items():
        for ev in f.events:
            if ev[0] == "include":
                parent[ev[2].resolve()] = k
    written = {key} | {k for k in files if plain[k] != files[k].text}
    for k in list(written):
        while k in parent:
            k = parent[k]
            written.add(k)
    dest = {key: target}
    for k in files:
        if k in written and k != key:
            dest[k] = target.parent / f"{files[k].path.stem}.tuned.xml"
    seen: dict[Path, Path] = {}
    originals = set(files)
    for k, d in dest.items():
        r = d.resolve()
        if r in originals or r in seen:
            raise TuneEditError(f"{d}: the tuned copy of {files[k].path} would overwrite "
                                f"{'a file of the model' if r in originals else 'another tuned copy'}; "
                                "name another --write")
        seen[r] = k
    moved = target.parent.resolve() != main.parent.resolve()
    include_paths: dict[Path, dict[int, str]] = {}
    for k in written:
        for ev in files[k].events:
            if ev[0] != "include":
                continue
            inc = ev[2].resolve()
            if inc in dest:
                new = dest[inc]
            elif moved:
                new = inc
            else:
                continue
            rel = Path(os.path.relpath(new.resolve(), target.parent.resolve())).as_posix()
            if rel != _attributes(ev[1].attrs).get("file"):
                include_paths.setdefault(k, {})[ev[1].start] = rel
    final = _apply(files, key, option, equalities, names, include_paths)
    order = [key] + [k for k in files if k in written and k != key]
    return [EditedFile(files[k].path, dest[k], files[k].text, final[k]) for k in order]


def mjcf_diff(before: str, after: str, name_before: str, name_after: str) -> str:
    """A unified diff of the two texts (what the tuned file changed)."""
    return "".join(difflib.unified_diff(before.splitlines(keepends=True),
                                        after.splitlines(keepends=True),
                                        fromfile=name_before, tofile=name_after))
