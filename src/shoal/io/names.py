"""File names made from labels: one slug function for every file shoal names after a case or a run.

Labels are the user's (``[[cases]] label = "0.1 m/s"``); they are kept as
written in the CSV files, the NetCDF file and the report, and only the file
names use :func:`safe_name` / :func:`figure_name`.
"""

from __future__ import annotations

import hashlib
import re

_UNSAFE = re.compile(r"[^A-Za-z0-9._-]+")


def safe_name(name: str, *, fallback: str = "run", max_length: int = 80) -> str:
    """A file-name-safe slug of ``name``: ASCII letters, digits, ``.``, ``_`` and ``-`` only.

    Examples
    --------
    >>> safe_name("thesis/3.7.2")
    'thesis-3.7.2'
    >>> safe_name("<script>alert(1)</script> ../../etc")
    'script-alert-1-script-..-..-etc'
    >>> safe_name("..")
    'run'
    """
    slug = _UNSAFE.sub("-", name).strip("-.")
    slug = slug[:max_length].strip("-.")
    return slug or fallback


def case_tag(case: str) -> str:
    """The part of a file name that names the case ``case`` (empty for the single unnamed case).

    A label that is already a safe name is used as it is; any other gets its
    slug and a short hash of the label, so two labels never share a file
    (``"a/b"`` and ``"a b"`` both slug to ``a-b``).

    Examples
    --------
    >>> case_tag("1"), case_tag("")
    ('1', '')
    >>> case_tag("0.1 m/s")
    '0.1-m-s-86f891'
    """
    if not case:
        return ""
    slug = safe_name(case, fallback="case", max_length=60)
    if slug == case:
        return slug
    return f"{slug}-{hashlib.sha1(case.encode('utf-8')).hexdigest()[:6]}"


def figure_name(case: str, kind: str) -> str:
    """The file name of the figure ``kind`` (``errors``, ``fdi``, ...) of case ``case`` in ``figures/``.

    Examples
    --------
    >>> figure_name("2", "errors"), figure_name("", "errors")
    ('case2_errors.png', 'errors.png')
    >>> "/" in figure_name("0.1 m/s", "errors") or " " in figure_name("0.1 m/s", "errors")
    False
    """
    tag = case_tag(case)
    return f"case{tag}_{kind}.png" if tag else f"{kind}.png"
