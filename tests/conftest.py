import os
import subprocess
import sys
from pathlib import Path

# the tests' own modules (scenes, specs), and the project root: the scripts package
sys.path.insert(0, str(Path(__file__).parent))
sys.path.insert(1, str(Path(__file__).resolve().parent.parent))


def pytest_configure(config):
    """Before the workers start (and in a run without them), compile the engine's kernels
    into numba's cache in two parallel processes (tests/_warm_kernels.py says why); an xdist
    worker finds them there. A failed warm-up only warns: the tests then show the error."""
    if hasattr(config, "workerinput") or os.environ.get("CDSIM_TEST_NO_WARMUP"):
        return
    script = Path(__file__).parent / "_warm_kernels.py"
    procs = [
        subprocess.Popen(
            [sys.executable, str(script), part],
            stdout=subprocess.DEVNULL,
            stderr=subprocess.PIPE,
            text=True,
        )  # fmt: skip
        for part in ("one", "two")
    ]
    for part, p in zip(("one", "two"), procs):
        _, err = p.communicate(timeout=900)
        if p.returncode:
            sys.stderr.write(
                f"warning: the kernels' warm-up (part {part}) failed:\n{err[-2000:]}\n"
            )
