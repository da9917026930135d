"""The commit-message check of ``make lint`` on a real git repository: the history before the
check was added is left alone, every later commit is held to it, merges are not."""

from __future__ import annotations

import shutil
import subprocess
import sys
from pathlib import Path

SCRIPT = Path(__file__).parents[2] / ".ci" / "commit_messages.py"
LONG = "x" * 73


def git(repo: Path, *args: str) -> None:
    subprocess.run(("git", "-C", str(repo), "-c", "user.name=t", "-c", "user.email=t@t",
                    *args), check=True, capture_output=True)


def commit(repo: Path, name: str, lines: int, message: str) -> None:
    (repo / name).write_text("".join(f"{i}\n" for i in range(lines)))
    git(repo, "add", "-A")
    git(repo, "commit", "-q", "-m", message)


def check(repo: Path) -> subprocess.CompletedProcess:
    return subprocess.run((sys.executable, ".ci/commit_messages.py"), cwd=repo,
                          capture_output=True, text=True)


def test_only_commits_from_the_check_on_are_held_to_it(tmp_path):
    repo = tmp_path / "repo"
    repo.mkdir()
    git(repo, "init", "-q", "-b", "main")
    commit(repo, "old.txt", 50, LONG)  # before the check: never reported
    (repo / ".ci").mkdir()
    shutil.copy(SCRIPT, repo / ".ci" / "commit_messages.py")
    git(repo, "add", "-A")
    git(repo, "commit", "-q", "-m", "Add the commit-message check\n\nSo subjects stay short.")
    commit(repo, "small.txt", 3, "A small change needs no body")
    done = check(repo)
    assert done.returncode == 0 and "2 commit(s) checked" in done.stdout, done.stderr

    commit(repo, "big.txt", 30, "A large change without a body")
    commit(repo, "long.txt", 2, LONG)
    done = check(repo)
    assert done.returncode == 1
    assert "'A large change without a body': 30 lines changed and no body" in done.stderr
    assert "the subject has 73 characters (at most 72)" in done.stderr
    assert done.stderr.count("commit message") == 2  # the old commit is not among them


def test_a_merged_branch_from_before_the_check_is_not_held_to_it(tmp_path):
    repo = tmp_path / "repo"
    repo.mkdir()
    git(repo, "init", "-q", "-b", "main")
    commit(repo, "base.txt", 1, "Base")
    git(repo, "checkout", "-q", "-b", "other")
    commit(repo, "other.txt", 40, LONG)  # another branch, not built on the check
    git(repo, "checkout", "-q", "main")
    (repo / ".ci").mkdir()
    shutil.copy(SCRIPT, repo / ".ci" / "commit_messages.py")
    git(repo, "add", "-A")
    git(repo, "commit", "-q", "-m", "Add the check\n\nWhy: readable logs.")
    git(repo, "merge", "-q", "--no-edit", "other")
    done = check(repo)
    assert done.returncode == 0 and "1 commit(s) checked" in done.stdout, done.stderr


def test_the_hook_checks_the_message_being_written(tmp_path):
    repo = tmp_path / "repo"
    repo.mkdir()
    git(repo, "init", "-q", "-b", "main")
    (repo / "big.txt").write_text("line\n" * 30)
    git(repo, "add", "-A")
    message = tmp_path / "MSG"
    message.write_text(LONG + "\n# a comment git strips\n")
    hook = (sys.executable, str(SCRIPT), str(message))
    done = subprocess.run(hook, cwd=repo, capture_output=True, text=True)
    assert done.returncode == 1 and "73 characters" in done.stderr
    assert "30 lines changed and no body" in done.stderr
    message.write_text("Short\n\nWhy it changed.\n")
    assert subprocess.run(hook, cwd=repo, capture_output=True).returncode == 0
    outside = subprocess.run(hook, cwd=tmp_path, capture_output=True, text=True)
    assert outside.returncode == 2 and "git diff --cached --numstat failed" in outside.stderr
    assert "Traceback" not in outside.stderr
