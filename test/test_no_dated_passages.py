"""No dated passage in the package, the scripts or the config: comments and docstrings say
what the code does and the reason that still holds; a run's figures and their history
belong in docs/performance.md, where a date can stay true.

A passage is dated when it names a date (2026-12-21, a year such as 2026, "December 21",
"21 Dec 2026") or a moment relative to its writing ("today", "yesterday", "this
morning", "this week", "last night", ...). The words are matched whole, so "todays_x" or
a port number is no passage.
"""
from __future__ import annotations

import re
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
SCANNED = ('robo_teleop', 'scripts', 'config')
SUFFIXES = {'.py', '.yaml', '.yml', '.xml', '.sh'}

_MONTH = (r'(?:January|February|March|April|May|June|July|August|September|October|'
          r'November|December|Jan|Feb|Mar|Apr|Jun|Jul|Aug|Sept|Sep|Oct|Nov|Dec)\.?')
PATTERNS = {
    'ISO date': re.compile(r'(?<![\d-])20\d\d-[01]\d-[0-3]\d(?!\d)'),
    'year': re.compile(r'(?<![\w.#/-])20[12]\d(?![\w.]*\d)(?!-\d)'),
    # case-sensitive: a capitalised month then a day or a year, or a day then a month
    'month and day': re.compile(rf'\b{_MONTH}\s+\d{{1,4}}\b|\b\d{{1,2}}(?:st|nd|rd|th)?\s+'
                                rf'{_MONTH}(?:\s|$)'),
    'relative time': re.compile(
        r'(?i)\b(?:today|yesterday|tonight|tomorrow|this (?:morning|afternoon|evening|'
        r'week|month)|last (?:night|week|month)|earlier today)\b'),
}


def dated_passages(text: str) -> list[tuple[int, str, str]]:
    """(line number, kind, the matched words) of each dated passage in ``text``."""
    found = []
    for number, line in enumerate(text.splitlines(), 1):
        for kind, pattern in PATTERNS.items():
            found += [(number, kind, m.group(0)) for m in pattern.finditer(line)]
    return found


def scanned_files(root: Path = ROOT) -> list[Path]:
    return sorted(p for top in SCANNED for p in (root / top).rglob('*')
                  if p.suffix in SUFFIXES and p.is_file() and '__pycache__' not in p.parts)


def offenders(root: Path = ROOT) -> list[str]:
    """``file:line: kind 'words'`` for every dated passage under ``root``'s scanned dirs."""
    out = []
    for path in scanned_files(root):
        for number, kind, words in dated_passages(path.read_text(errors='replace')):
            out.append(f'{path.relative_to(root)}:{number}: {kind} {words!r}')
    return out


def test_no_file_in_the_package_scripts_or_config_has_a_dated_passage():
    assert scanned_files(), 'nothing scanned: the layout changed'
    found = offenders()
    assert not found, ('dated passages (state the reason alone; figures go to '
                       'docs/performance.md):\n' + '\n'.join(found))


PLANTED = '''\
"""Fast now.

Measured on 2026-12-21 (loop bench): 999 Hz.
"""
# seen on December 21, and again on 22 Dec 2026
X = 1   # yesterday this was 2; Today it is 1
# This morning's run and this week's and last night's
# in 2025 it was slower
'''

CLEAN = '''\
"""The kernel's real-time throttle stops every real-time task for up to 50 ms.

Fixed upstream in ros2/rmw_fastrtps#890; v2.14.2 and port 7400 are no dates, nor is
2000 Hz, 1/2026 of a cycle, 0x2026, a 2019.5 ms gap, ids 2021-2023 nor 12020.
A mayday; in lower case "we may 3 times"; Mayer 2 and a todays_total variable.
"""
BUDGET = 0.2026
'''


def test_the_checker_catches_each_kind_of_dated_passage_and_says_where(tmp_path):
    assert [(n, kind) for n, kind, _ in dated_passages(PLANTED)] == [
        (3, 'ISO date'),
        (5, 'year'), (5, 'month and day'), (5, 'month and day'),
        (6, 'relative time'), (6, 'relative time'),
        (7, 'relative time'), (7, 'relative time'), (7, 'relative time'),
        (8, 'year'),
    ]
    for top in SCANNED:
        (tmp_path / top).mkdir()
    (tmp_path / 'config' / 'sub').mkdir()
    (tmp_path / 'config' / 'sub' / 'bad.yaml').write_text('a: 1\nb: 2  # tuned today\n')
    (tmp_path / 'scripts' / 'bad.txt').write_text('today\n')          # not a scanned kind
    (tmp_path / 'robo_teleop' / 'clean.py').write_text(CLEAN)
    assert offenders(tmp_path) == ["config/sub/bad.yaml:2: relative time 'today'"]


def test_the_checker_leaves_legitimate_text_alone():
    assert dated_passages(CLEAN) == []
