"""The code commit and CPU a run records in its ``train_summary.json``."""

from __future__ import annotations

import subprocess

from wh_rl.common.build_info import code_commit, cpu_name, cpuinfo_value


def git(*args, cwd):
    return subprocess.run(["git", "-c", "user.name=t", "-c", "user.email=t@t", *args], cwd=cwd, check=True,
                          capture_output=True, text=True).stdout.strip()


def test_commit_is_heads_short_hash_and_dirty_when_a_tracked_file_changed(tmp_path):
    git("init", "-q", cwd=tmp_path)
    (tmp_path / "a.py").write_text("x = 1\n")
    git("add", "a.py", cwd=tmp_path)
    git("commit", "-q", "-m", "one", cwd=tmp_path)
    head = git("rev-parse", "--short", "HEAD", cwd=tmp_path)
    assert code_commit(tmp_path) == head
    (tmp_path / "untracked.txt").write_text("a run's output\n")  # untracked files are not the code
    assert code_commit(tmp_path) == head
    for report in (tmp_path / "docs" / "results" / "table1.md", tmp_path / "NOTES.md"):  # nor the reports
        report.parent.mkdir(parents=True, exist_ok=True)
        report.write_text("old\n")
        git("add", str(report), cwd=tmp_path)
    git("commit", "-q", "-m", "reports", cwd=tmp_path)
    head = git("rev-parse", "--short", "HEAD", cwd=tmp_path)
    for report in (tmp_path / "docs" / "results" / "table1.md", tmp_path / "NOTES.md"):
        report.write_text("remade\n")
    assert code_commit(tmp_path) == head
    (tmp_path / "a.py").write_text("x = 2\n")
    assert code_commit(tmp_path) == f"{head}-dirty"


def test_no_commit_outside_a_git_checkout(tmp_path):
    assert code_commit(tmp_path) is None  # an installed wheel: no .git beside the package
    (tmp_path / ".git").write_text("gitdir: /nonexistent\n")  # a broken worktree link: git fails
    assert code_commit(tmp_path) is None


def test_cpu_name_is_the_first_model_name_line_of_cpuinfo(tmp_path):
    cpuinfo = tmp_path / "cpuinfo"
    cpuinfo.write_text("processor\t: 0\nmodel name\t: AMD EPYC 7B13\nflags\t\t: fpu avx2\n\n"
                       "processor\t: 1\nmodel name\t: other\n")
    assert cpu_name(cpuinfo) == "AMD EPYC 7B13"
    assert cpuinfo_value("flags", cpuinfo) == "fpu avx2"
    assert cpuinfo_value("microcode", cpuinfo) is None
    assert cpu_name(tmp_path / "absent") is None
