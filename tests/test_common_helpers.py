"""The shared helpers: the atomic writer keeps the old file on an error, the parser's one-line errors."""

import os
import signal
import subprocess
import sys
import textwrap
from pathlib import Path

import pytest

from neurodrone_common import ArgumentParser, AtomicFile, atomic_write

ROOT = Path(__file__).resolve().parents[1]


def test_atomic_write_writes_text_bytes_and_callables(tmp_path):
    atomic_write(tmp_path / "a" / "text.txt", "héllo")        # the folder is created
    atomic_write(tmp_path / "bytes.bin", b"\x00\x01")
    atomic_write(tmp_path / "call.bin", lambda file: file.write(b"xyz"))
    assert (tmp_path / "a" / "text.txt").read_text(encoding="utf-8") == "héllo"
    assert (tmp_path / "bytes.bin").read_bytes() == b"\x00\x01"
    assert (tmp_path / "call.bin").read_bytes() == b"xyz"
    assert not list(tmp_path.rglob("*.tmp"))


def test_atomic_write_leaves_the_old_file_on_an_error(tmp_path):
    target = tmp_path / "results.json"
    target.write_text("old")
    os.chmod(target, 0o640)

    def failing(file):
        file.write(b"half")
        raise RuntimeError("disk full")

    with pytest.raises(RuntimeError, match="disk full"):
        atomic_write(target, failing)
    assert target.read_text() == "old" and not list(tmp_path.glob(".*.tmp"))
    atomic_write(target, "new")
    assert target.read_text() == "new"
    assert target.stat().st_mode & 0o777 == 0o640    # the replaced file's permissions are kept


def test_atomic_file_streams_chunks_and_commits_once(tmp_path):
    target = tmp_path / "rows.csv"
    target.write_text("old\n")
    os.chmod(target, 0o640)
    with AtomicFile(target) as new:
        with new.open("w") as file:
            for k in range(3):
                file.write(f"{k}\n")
                assert target.read_text() == "old\n"        # untouched until the commit
        assert new.temporary.parent == tmp_path and new.temporary.name.startswith(".rows.csv.")
    assert target.read_text() == "0\n1\n2\n" and new.committed
    assert target.stat().st_mode & 0o777 == 0o640
    assert sorted(p.name for p in tmp_path.iterdir()) == ["rows.csv"]
    # written through its path by a library of its own, with the target's suffix
    with AtomicFile(tmp_path / "plot.png", suffix=".png") as new:
        assert new.temporary.suffix == ".png"
        new.temporary.write_bytes(b"png")
    assert (tmp_path / "plot.png").read_bytes() == b"png"
    with pytest.raises(FileNotFoundError):
        AtomicFile(tmp_path / "missing" / "x.csv", create_folder=False)


def test_atomic_file_keeps_the_old_file_when_the_writing_fails(tmp_path):
    target = tmp_path / "events.h5"
    target.write_bytes(b"old")
    with pytest.raises(KeyboardInterrupt):
        with AtomicFile(target, suffix=".part") as new:
            with new.open("wb") as file:
                file.write(b"half of the new file")
                raise KeyboardInterrupt
    assert target.read_bytes() == b"old" and new.aborted and not new.temporary.exists()
    assert sorted(p.name for p in tmp_path.iterdir()) == ["events.h5"]


def test_a_crash_in_the_middle_of_a_streamed_write_leaves_the_old_file_intact(tmp_path):
    """A process killed (SIGKILL: no clean-up runs) after half of its chunks: the target still
    holds the whole old file; only the temporary file beside it is left over."""
    target = tmp_path / "angles.csv"
    target.write_text("t_us,angle_deg\nold rows\n")
    script = textwrap.dedent(f"""
        import os, signal, sys
        from neurodrone_common.atomic import AtomicFile
        new = AtomicFile({str(target)!r})
        file = new.open("w")
        for k in range(1000):
            file.write(f"{{k}},1.0\\n")
            if k == 500:
                file.flush()
                print("half", flush=True)
                os.kill(os.getpid(), signal.SIGKILL)
    """)
    done = subprocess.run([sys.executable, "-c", script], cwd=ROOT, capture_output=True, text=True, timeout=60,
                          env={**os.environ, "PYTHONPATH": str(ROOT)})
    assert done.returncode == -signal.SIGKILL and done.stdout.strip() == "half", done.stderr
    assert target.read_text() == "t_us,angle_deg\nold rows\n"
    leftovers = [p for p in tmp_path.iterdir() if p != target]
    assert len(leftovers) == 1 and leftovers[0].name.startswith(".angles.csv.")
    assert leftovers[0].read_text().startswith("0,1.0\n")       # the half-written data never reached the target


def test_parser_error_is_one_line_and_exit_code_2(capsys):
    parser = ArgumentParser(prog="tool")
    parser.add_argument("--n", type=int)
    with pytest.raises(SystemExit) as exit_info:
        parser.parse_args(["--n", "x"])
    assert exit_info.value.code == 2
    assert capsys.readouterr().err == "error: argument --n: invalid int value: 'x'\n"


class _Usage(Exception):
    pass


def test_parser_raises_the_given_error_type_in_sub_commands_too():
    parser = ArgumentParser(prog="tool", error_type=_Usage)
    sub = parser.add_subparsers(dest="command")
    report = sub.add_parser("report")
    report.add_argument("--format", choices=("md", "json"))
    with pytest.raises(_Usage, match="invalid choice: 'pdf'"):
        parser.parse_args(["report", "--format", "pdf"])
    with pytest.raises(_Usage, match="invalid choice"):
        parser.parse_args(["nope"])


def test_exit_command_keeps_the_code_the_output_and_the_atexit_handlers(tmp_path):
    """exit_command ends the process with main()'s code; what was printed (unflushed), written
    and registered with atexit is all there, and the garbage collector's objects were frozen."""
    script = tmp_path / "command.py"
    marker = tmp_path / "atexit.txt"
    script.write_text(textwrap.dedent(f"""
        import atexit, gc, sys
        from neurodrone_common.cli import exit_command
        atexit.register(lambda: open({str(marker)!r}, "w").write(str(gc.get_freeze_count() > 0)))
        print("no newline, not flushed", end="")
        sys.stderr.write("on stderr")
        exit_command(3)
    """))
    done = subprocess.run([sys.executable, str(script)], capture_output=True, text=True,
                          cwd=Path(__file__).resolve().parents[1])
    assert done.returncode == 3
    assert done.stdout == "no newline, not flushed"
    assert done.stderr == "on stderr"
    assert marker.read_text() == "True"
