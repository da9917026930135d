#!/usr/bin/env python3
"""Commit messages a maintainer can read: a subject of at most 72 characters, and a body
saying why for any change larger than a few lines (CONTRIBUTING.md).

``make lint`` runs it over the commits from the one that added this file to HEAD (the older
history is what it is), merges left out. As a git hook it checks the message being written:

    ln -s ../../.ci/commit_messages.py .git/hooks/commit-msg
"""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

SUBJECT_MAX = 72
TRIVIAL_LINES = 20  # a change of more lines than this needs a body
THIS = ".ci/commit_messages.py"


def problems(subject: str, body: str, changed_lines: int) -> list[str]:
    """What is wrong with one message (nothing: an empty list)."""
    found = []
    if not subject.strip():
        found.append("the subject is empty")
    if len(subject) > SUBJECT_MAX:
        found.append(f"the subject has {len(subject)} characters (at most {SUBJECT_MAX})")
    if changed_lines > TRIVIAL_LINES and not body.strip():
        found.append(f"{changed_lines} lines changed and no body: say why below the subject "
                     "(after a blank line)")
    return found


def git(*args: str) -> str:
    return subprocess.run(("git", *args), check=True, capture_output=True, text=True).stdout


def changed(numstat: str) -> int:
    """Lines added plus removed in ``git --numstat`` output (a binary file counts as one)."""
    total = 0
    for line in numstat.splitlines():
        parts = line.split("\t")
        if len(parts) == 3:
            total += sum(int(n) if n.isdigit() else 1 for n in parts[:2])
    return total


def check_message_file(path: Path) -> list[str]:
    """The commit-msg hook: the message being committed, against the staged change."""
    lines = [line for line in path.read_text(encoding="utf-8").splitlines()
             if not line.startswith("#")]
    subject = lines[0] if lines else ""
    body = "\n".join(lines[1:])
    return problems(subject, body, changed(git("diff", "--cached", "--numstat")))


def check_history() -> tuple[list[str], int]:
    """(problems, commits checked) of the commits since this check was added."""
    added = git("log", "--diff-filter=A", "--format=%H", "--", THIS).split()
    if not added:  # not committed yet, or a shallow clone without that commit
        return [], 0
    base = added[-1]
    commits = [base] + git("rev-list", "--reverse", "--no-merges", "--ancestry-path",
                           f"{base}..HEAD").split()
    found = []
    for sha in commits:
        subject, _, body = git("show", "-s", "--format=%s%x00%b", sha).partition("\0")
        for problem in problems(subject, body, changed(git("show", "--numstat", "--format=",
                                                           sha))):
            found.append(f"{sha[:10]} {subject[:50]!r}: {problem}")
    return found, len(commits)


def main(argv: list[str]) -> int:
    try:
        if len(argv) > 1:  # git passes the message file to a commit-msg hook
            found, count = check_message_file(Path(argv[1])), 0
        else:
            found, count = check_history()
    except subprocess.CalledProcessError as exc:
        print(f"commit messages: {' '.join(exc.cmd)} failed: {exc.stderr.strip()}",
              file=sys.stderr)
        return 2
    for problem in found:
        print(f"commit message {problem}" if len(argv) == 1 else f"commit message: {problem}",
              file=sys.stderr)
    if not found and len(argv) == 1:
        print(f"commit messages: {count} commit(s) checked, subjects <= {SUBJECT_MAX} "
              "characters, bodies where needed")
    return 1 if found else 0


if __name__ == "__main__":
    sys.exit(main(sys.argv))
