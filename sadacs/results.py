"""The output table of a run, shared by the fast solver and both references: one column ``t`` and
one per channel component (SCENARIOS.md, "Output channels"), and the failure of a run that left
its physics with the table up to where it stopped."""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np


@dataclass
class SimulationResult:
    """t : (n,) s. columns : names (``<channel>.<component>``). data : (n, ncols).
    counters : steps, rhs_evals, merges, eigensolutions, mode_updates, mode_cache_hits,
    reductions, reduction_cache_hits, setup_s, loop_s, envelope (the run's validity
    indicators: ``rate_ratio``, ``spin_phase_rad``, ``flex_rotation_rad``; see
    :meth:`Simulator.envelope_warnings`).
    updates : one dict per mode update. warnings : the run left the validity envelope (text)."""
    t: np.ndarray
    columns: list[str]
    data: np.ndarray
    counters: dict = field(default_factory=dict)
    updates: list = field(default_factory=list)
    warnings: list = field(default_factory=list)

    def to_frame(self):
        import pandas as pd
        df = pd.DataFrame(self.data, columns=self.columns)
        df.insert(0, "t", self.t)
        return df

    def column(self, name: str) -> np.ndarray:
        return self.data[:, self.columns.index(name)]

    def write(self, path) -> None:
        write_table(self.to_frame(), path)


def part_path(path):
    """The temporary name a writer of ``path`` writes to before renaming it over ``path`` (atomic):
    unique to the process, so two writers of one output never share it (they did: one crashed on
    the rename and the table left was a mixture of both runs)."""
    import os
    import threading
    from pathlib import Path
    path = Path(path)
    return path.with_name(f"{path.name}.{os.getpid()}.{threading.get_ident()}.part")


def replace_atomically(path, write) -> None:
    """``write(tmp)`` to this writer's temporary file (:func:`part_path`), then rename it over
    ``path``: readers see the old file or the whole new one; a failed write leaves no .part."""
    tmp = part_path(path)
    try:
        write(tmp)
        tmp.replace(path)
    finally:
        tmp.unlink(missing_ok=True)


def write_table(df, path) -> None:
    from pathlib import Path
    path = Path(path)
    if path.suffix not in (".csv", ".parquet"):
        raise ValueError(f"{path}: output must be .csv or .parquet")
    path.parent.mkdir(parents=True, exist_ok=True)
    if path.suffix == ".parquet":
        replace_atomically(path, lambda tmp: df.to_parquet(tmp, index=False))
    else:
        replace_atomically(path, lambda tmp: df.to_csv(tmp, index=False, float_format="%.12g"))


class SimulationFailed(RuntimeError):
    """A run that left its physics: non-finite state, a gimbal approaching lock, an elastic
    deflection beyond what the linear flexible model can mean. ``time`` (s) and ``where`` (the
    hinge, body or channel) locate it, ``cause`` says why and which setting addresses it;
    ``partial`` is the output table up to that sample (a :class:`SimulationResult`)."""

    def __init__(self, message: str, time: float, where: str, cause: str, partial: SimulationResult):
        super().__init__(message)
        self.time, self.where, self.cause, self.partial = time, where, cause, partial


class SimulationInterrupted(KeyboardInterrupt):
    """A run stopped by the user (SIGINT, Ctrl-C). ``time`` (s): the last sample recorded;
    ``partial``: the output table up to it (a :class:`SimulationResult`)."""

    def __init__(self, time: float, partial: SimulationResult):
        super().__init__(f"interrupted at t = {time:.6g} s")
        self.time, self.partial = time, partial
