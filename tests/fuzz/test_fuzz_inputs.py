"""A few hundred seeded mutations of real DICOM, NIfTI and STL files (issue 12, part 3): every one
ends in a clear refusal or a sound result, never a traceback, a hang or a memory blow-up.

Each case runs in a worker process with a memory limit and a per-case time bound, so a hang or an
allocation beyond the cap is caught and named instead of stopping the suite. Run alone with
`pytest tests/fuzz -q`; FUZZ_CASES and FUZZ_SEED change the number of cases and the seed,
FUZZ_NO_SHARED=1 uses the synthetic seeds even where the shared data is present.
"""

from __future__ import annotations

import contextlib
import multiprocessing
import os
import time
from collections import Counter
from pathlib import Path

import pytest

from acetadesk.base.paths import shared_data_dir
from tests.fuzz.fuzz_cases import make_cases, seed_inputs, worker

CASES = int(os.environ.get("FUZZ_CASES", "300"))
SEED = int(os.environ.get("FUZZ_SEED", "12"))
CASE_SECONDS = 30.0
"""Longest a single case may take before it counts as a hang."""
BUDGET_BYTES = 2 * 2**30
"""The memory the worker is told the machine has; the worker's address space is capped at 3x."""


class Worker:
    """One worker process answering cases; restarted after a hang or a death."""

    def __init__(self, stderr_path: Path) -> None:
        self.stderr_path = stderr_path
        self.context = multiprocessing.get_context("spawn")
        self._start()

    def _start(self) -> None:
        self.conn, child = self.context.Pipe()
        self.process = self.context.Process(
            target=worker, args=(child, BUDGET_BYTES, str(self.stderr_path)), daemon=True
        )
        self.process.start()
        child.close()

    def run(self, case, timeout: float) -> tuple[str, str]:
        self.conn.send(case)
        if not self.conn.poll(timeout):
            self.stop(kill=True)
            self._start()
            return "hang", f"no answer within {timeout:g} s"
        try:
            return self.conn.recv()
        except EOFError:
            code = self.process.exitcode
            self.stop(kill=True)
            self._start()
            return "crash", f"the worker died (exit code {code}): a crash or a memory blow-up in C code"

    def stop(self, kill: bool = False) -> None:
        if kill:
            self.process.kill()
        else:
            with contextlib.suppress(BrokenPipeError, OSError):
                self.conn.send(None)
        self.process.join(10)
        if self.process.is_alive():
            self.process.kill()
            self.process.join(5)


@pytest.mark.timeout(600)
def test_mutated_inputs_end_in_a_clear_error_or_a_sound_result(tmp_path):
    shared = shared_data_dir()
    use_shared = shared.is_dir() and not os.environ.get("FUZZ_NO_SHARED")
    seeds = seed_inputs(shared if use_shared else None, tmp_path / "seeds")
    cases = make_cases(seeds, tmp_path / "cases", CASES, SEED)
    stderr_path = tmp_path / "worker-stderr.txt"
    pool = Worker(stderr_path)
    outcomes: list[tuple[str, str, object]] = []
    started = time.perf_counter()
    try:
        # the first case also pays for the worker's imports
        for i, case in enumerate(cases):
            status, detail = pool.run(case, CASE_SECONDS * (3 if i == 0 else 1))
            outcomes.append((status, detail, case))
    finally:
        pool.stop()
    took = time.perf_counter() - started
    counts = Counter(status for status, _, _ in outcomes)
    must = sum(c.must_refuse for c in cases)
    print(f"\n{len(cases)} fuzz cases in {took:.1f} s: {dict(counts)}; {must} had to be refused")
    bad = [(c.kind, c.mutation, detail) for status, detail, c in outcomes if status in ("crash", "hang")]
    bad += [(c.kind, c.mutation, "accepted") for status, _, c in outcomes if c.must_refuse and status == "ok"]
    assert not bad, "\n\n".join(f"{kind} [{mutation}]:\n{detail}" for kind, mutation, detail in bad[:8])
    assert counts["refused"] > 0 and counts["ok"] > 0  # the mutations reach both outcomes
    noise = stderr_path.read_text(errors="replace").strip() if stderr_path.exists() else ""
    assert not noise, f"third-party text on stderr:\n{noise[:2000]}"
