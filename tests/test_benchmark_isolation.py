"""The benchmarks' own measurement: a child's peak memory is its own, and each benchmark runs in
a process of its own.

A child that ``subprocess`` starts inherits its parent's peak in ``ru_maxrss`` on Linux (the
reason for :func:`benchmarks._child.peak_rss_mib`); these tests hold a large array in the test's
process while a small child runs, so they fail wherever the child's figure includes the parent.
"""

import json
import sys

import numpy as np
import pytest

from benchmarks._child import peak_rss_mib, run_module_measured

linux_only = pytest.mark.skipif(not sys.platform.startswith("linux"), reason="VmHWM is Linux's")

#: Memory the test's process holds while its child runs (MiB).
PARENT_HOLDS_MIB = 400


def _resident_mib():
    """This process's resident memory now (MiB; Linux's VmRSS)."""
    with open("/proc/self/status") as status:
        return next(int(line.split()[1]) for line in status if line.startswith("VmRSS:")) / 1024.0


@linux_only
def test_peak_rss_covers_an_allocation():
    resident = _resident_mib()
    block = np.ones(int(200 * 2 ** 20 // 8))  # 200 MiB, every page written
    after = peak_rss_mib()
    del block
    # at least what was resident plus the block (the peak before may be higher: earlier tests)
    assert after >= resident + 190.0


@linux_only
def test_a_childs_peak_is_its_own(tmp_path):
    held = np.ones(int(PARENT_HOLDS_MIB * 2 ** 20 // 8))
    assert peak_rss_mib() >= PARENT_HOLDS_MIB
    document = tmp_path / "small.json"
    document.write_text(json.dumps({"a": 1}))
    _, child_mib = run_module_measured("json.tool", document)
    del held  # held until the child has ended
    # a bare Python with json: 10-30 MiB here; ru_maxrss would say at least the parent's 400
    assert 1.0 < child_mib < 100.0


def test_a_failing_module_is_one_clear_error(tmp_path):
    with pytest.raises(RuntimeError, match=r"python -m json\.tool failed \(exit 2\): .*missing\.json"):
        run_module_measured("json.tool", tmp_path / "missing.json")


def test_each_benchmark_runs_in_a_process_of_its_own(tmp_path):
    """``python -m benchmarks NAME --json FILE``: the rows come back from the benchmark's own
    process (the parent never imports it), as JSON with plain numbers."""
    import subprocess

    from benchmarks._child import REPO, child_env

    out = tmp_path / "rows.json"
    code = ("import sys, benchmarks.__main__ as table\n"
            "status = table.main(['dualcopter', '--quick', '--json', sys.argv[1]])\n"
            "assert 'benchmarks.dualcopter' not in sys.modules, 'the benchmark ran in the parent'\n"
            "sys.exit(status)\n")
    done = subprocess.run([sys.executable, "-c", code, str(out)], cwd=REPO, env=child_env(), capture_output=True,
                          text=True, timeout=300)
    assert done.returncode == 0, done.stderr[-2000:]
    rows = json.loads(out.read_text())["rows"]
    assert rows and all(isinstance(row["value"], float) for row in rows)
    step = next(row for row in rows if row["name"].startswith("dualcopter step"))
    assert 0.0 < step["value"] < 1e4  # µs per 1 ms step: a measured time, not a placeholder
