r"""Per-student feedback in Markdown, safe whatever a submission writes.

A submission controls some of the text that ends up in its feedback: the
messages of the exceptions it raises, the names of its exception classes,
where they were raised, its cells' labels. That text is never trusted:

* :func:`quote` puts a submission's text in a code span, on one line
  (every line break and control character becomes one space), with
  backticks replaced so that the span cannot be closed early, ``<`` and
  ``>`` replaced by ``‹`` and ``›`` (no HTML, whatever renders the file) and
  the length capped. :mod:`autograder.scoring` quotes every such text where
  it enters a check's message.
* :func:`safe_line` renders one message or note as one line of Markdown:
  outside the code spans every character that could start markup
  (``* _ [ ] < > & $ ~`` and the backslash, and backticks that do not pair up) is escaped,
  inside them nothing is interpreted anyway. The feedback writes every
  message, note and name through it, after a prefix of its own, so nothing a
  submission writes can start a line of the feedback or carry markup, even a
  message that was built without :func:`quote`.

:func:`render_feedback` writes a student's whole feedback file. When a graded
function loses points and a function it uses (``uses`` in the contract,
followed transitively, e.g. ``mcl_step`` on ``resample``) lost points too
for the same student, the feedback says so: the earlier function is the
one to fix first.
"""

from __future__ import annotations

import re
from collections.abc import Iterable, Mapping, Sequence
from typing import Any

from autograder.contract import Contract, load_contract

__all__ = ["LINE_LIMIT", "QUOTE_LIMIT", "dependency_notes", "quote", "render_feedback",
           "safe_line"]

#: Characters of a submission's text kept in one quote.
QUOTE_LIMIT = 200
#: Characters of one rendered feedback line (message or note).
LINE_LIMIT = 1200

# Every line break Python's str.splitlines() knows, other control and format characters.
_BREAKS = re.compile(r"[\x00-\x1f\x7f-\x9f\u2028\u2029\u200b-\u200f\u202a-\u202e\u2066-\u2069"
                     r"\ufeff\s]+")
_OUTSIDE_ESCAPES = {"\\": "\\\\", "*": "\\*", "[": "\\[", "]": "\\]", "$": "\\$", "~": "\\~",
                    "&": "&amp;", "<": "&lt;", ">": "&gt;"}
_UNDERSCORE = re.compile(r"(?<![A-Za-z0-9])_|_(?![A-Za-z0-9])")


def one_line(text: str) -> str:
    """``text`` with every run of line breaks, control characters and spaces made one space."""
    return _BREAKS.sub(" ", text).strip()


def _inside(text: str) -> str:
    """Content of a code span: no backtick, no angle bracket."""
    return text.replace("`", "'").replace("<", "\u2039").replace(">", "\u203a")


def quote(text: object, limit: int = QUOTE_LIMIT) -> str:
    """A submission's text as a one-line Markdown code span, capped at ``limit`` characters.

    Parameters
    ----------
    text : object
        Untrusted text (``str()`` is taken).
    limit : int
        Characters kept; the rest is dropped and counted after the span.

    Returns
    -------
    str
        ```` `text` ````, or ``"(empty)"`` for empty text.

    Examples
    --------
    >>> quote("<b>bold</b>")
    '`‹b›bold‹/b›`'
    """
    flat = one_line(str(text))
    if not flat:
        return "(empty)"
    more = ""
    if len(flat) > limit:
        more = f" (+{len(flat) - limit} characters)"
        flat = flat[:limit] + "..."
    return f"`{_inside(flat)}`{more}"


def _outside(text: str) -> str:
    escaped = "".join(_OUTSIDE_ESCAPES.get(ch, ch) for ch in text)
    return _UNDERSCORE.sub(r"\\_", escaped)


def safe_line(text: object, limit: int = LINE_LIMIT) -> str:
    """One message as one line of Markdown that carries no markup but its code spans.

    Parameters
    ----------
    text : object
        A check's message or a note (possibly holding untrusted text).
    limit : int
        Characters kept before rendering.

    Returns
    -------
    str
        Outside code spans, characters that could start markup are escaped
        (HTML's ``< > &`` as entities); code spans keep their content with
        ``<`` and ``>`` replaced. A lone backtick is shown as ``'``.

    Examples
    --------
    >>> safe_line("<script> raised `<b>`")
    '&lt;script&gt; raised `‹b›`'
    """
    flat = one_line(str(text))
    if len(flat) > limit:
        flat = flat[:limit] + "..."
    parts = flat.split("`")
    if len(parts) % 2 == 0:  # a backtick without its pair: none of them delimits a span
        return _outside(flat.replace("`", "'"))
    out = []
    for k, part in enumerate(parts):
        if k % 2 == 0:
            out.append(_outside(part))
        else:
            content = _inside(part).strip() or "'"
            out.append(f"`{content}`")
    return "".join(out)


# --------------------------------------------------------------------------- dependencies


def dependency_notes(functions: Mapping[str, tuple[float, float]],
                     contract: Contract | None = None) -> dict[str, str]:
    """Which lost points a failing function it uses may explain.

    Parameters
    ----------
    functions : mapping
        ``{function: (points, max_points)}`` of one student, every notebook.
    contract : Contract, optional

    Returns
    -------
    dict
        ``{function: note}`` for every function that lost points while a
        function it uses (transitively) lost points too, e.g. ``"mcl_step
        uses your resample from 04_resampling, which lost points: fix it
        first"``.
    """
    contract = contract or load_contract()
    lost = {n for n, (p, m) in functions.items() if p < m}
    notes: dict[str, str] = {}
    for name in contract.graded_names & lost:
        failing = [n for n in contract.uses_closure(name) if n in lost]
        if not failing:
            continue
        named = [f"{n} from {contract.function(n).notebook}" for n in failing]
        if len(named) == 1:
            notes[name] = (f"{name} uses your {named[0]}, which lost points: fix it first")
        else:
            listed = ", ".join(named[:-1]) + f" and {named[-1]}"
            notes[name] = (f"{name} uses your {listed}, which lost points: fix them first")
    return notes


# --------------------------------------------------------------------------- the file


def _points(value: Any) -> str:
    return f"{float(value):g}"


def render_feedback(student: str, results: Sequence[Mapping[str, Any]], notes: Iterable[str],
                    contract: Contract | None = None) -> str:
    """The Markdown feedback of one student from their result files.

    Parameters
    ----------
    student : str
        The student's folder name (shown escaped).
    results : sequence of mapping
        The student's unit results (``OUT/results/<student>/<notebook>.json``
        content): ``notebook``, ``points``, ``max_points``, ``notes`` and
        ``functions`` (:meth:`autograder.scoring.FunctionResult.to_dict`).
    notes : iterable of str
        Notes about the student's folder (files ignored, ...).
    contract : Contract, optional

    Returns
    -------
    str
        The file's text. Every line starts with text the grader wrote
        (a heading, ``Total:``, ``- note:``, ``- **function**:`` or ``  - ``);
        messages and notes follow, each on its one line, through
        :func:`safe_line`.
    """
    from autograder.scoring import FunctionResult

    contract = contract or load_contract()
    total = sum(float(r["points"]) for r in results)
    top = sum(float(r["max_points"]) for r in results)
    parsed = [(r, [FunctionResult.from_dict(f) for f in r["functions"]]) for r in results]
    explained = dependency_notes({f.name: (f.points, f.max_points)
                                  for _, fs in parsed for f in fs}, contract)
    lines = [f"# Feedback for {safe_line(student, 200)}", "",
             f"Total: **{_points(total)} / {_points(top)}** points", ""]
    lines += [f"- {safe_line(n)}" for n in notes]
    for r, functions in parsed:
        lines += ["", f"## {safe_line(r['notebook'], 100)}: {_points(r['points'])} / "
                      f"{_points(r['max_points'])}", ""]
        lines += [f"- note: {safe_line(n)}" for n in r.get("notes", [])]
        for fr in functions:
            mark = "full marks" if fr.points >= fr.max_points else "points lost"
            lines.append(f"- **{safe_line(fr.name, 100)}**: {_points(fr.points)} / "
                         f"{_points(fr.max_points)} ({mark})")
            if fr.name in explained:
                lines.append(f"  - {safe_line(explained[fr.name])}")
            lines += [f"  - {safe_line(n)}" for n in fr.notes]
            lines += [f"  - {safe_line(c.message)} (-{_points(c.max_points - c.points)})"
                      for c in fr.checks if not c.passed and c.message]
    return "\n".join(lines) + "\n"
