"""Parameter studies over scenario variants: ``sadacs sweep``.

``--vary KEY=[v1, v2, ...]`` (repeatable; the values a TOML array) spans the Cartesian product
of the given keys; each point is the scenario with those ``--set`` overrides, run by the fast
solver. Every point is validated before any run starts (a bad key or value refuses the whole
sweep, naming it). Each run gives one row: the overrides, the cost counters and, for every
output column, its minimum, maximum and final value. Runs go one after another, or on a Dask
scheduler: ``--workers N`` (a local cluster of N single-threaded worker processes bound to
127.0.0.1) or ``--scheduler ADDRESS`` (a running cluster); points go to the workers in chunks of
a few (:func:`chunk_size`: about four tasks per worker slot, at most :data:`CHUNK_MAX` points) and
results are taken as the chunks complete.

Sweeps that lose nothing
------------------------
Journal. With a journal (:class:`Journal`; the CLI keeps one at ``OUT.journal.jsonl`` next to
``-o OUT``, or at ``--journal PATH``; without either, stdout mode, there is none) every finished
point is appended at once as one JSON line, written with one ``write`` and ``fsync``'ed, so a
SIGKILL loses at most the points in flight (on Dask, the chunks in flight). The file (JSON Lines, UTF-8)::

    {"format": "sadacs-sweep-journal", "version": 1, "scenario": "<path>",
     "scenario_sha256": "<sha256 of the file's bytes>", "variant": "ci" | null,
     "files": {"<absolute path>": "<sha256>", ...}, "overrides": [...], "vary": [[key, [values]], ...],
     "points": N, "created": "<UTC ISO time>"}
    {"index": i, "of": N, "digest": "<sha256>", "overrides": ["KEY=VALUE", ...], "row": {...}}
    ...

The first line is the header; one line per finished point follows, in completion order. A
point's ``digest`` is the sha256 of the canonical JSON of the scenario file's sha256, the
variant, the point's full override list (``--set`` then the varied keys) and the sha256 of every
file its components read (meshes, matrices, NASTRAN decks...): it identifies the point's input.
``row`` is the point's table row (:func:`run_point`; floats as JSON numbers, ``NaN`` allowed).

Resume. A sweep given an existing journal runs only the points whose digest is not in it and
returns the table of every point in the original point order. A point recorded as failed
(``status = "failed: ..."``: the run left its physics) is a result, kept, not rerun; pass
``force`` (``--force``) to run everything again. Journal lines of points that are not in this
sweep (another ``--vary`` or ``--set``) are ignored by :class:`Sweep`, with a message (it
counts them: ``foreign``); the command line refuses such a journal (``keep_foreign=False``,
before any resume message) unless ``--force`` (completing
this sweep would delete the journal with them). A sweep that adds values to a ``--vary`` has
none: it resumes. A journal made from other
content of the scenario file, another variant or other content of a file the scenario reads is
refused (:class:`JournalMismatch`, a ``ValueError``: exit code 2) unless ``force``, which
discards it and starts over. A file that is not a sweep journal is never overwritten, even with
``force``. A torn last line (a SIGKILL during its write) is dropped and the file truncated to
its last whole line. The journal is locked (``flock``) while a sweep writes it: a second sweep
on the same journal is refused. The CLI deletes the journal once the complete table is written,
so a journal next to an output means that output is partial.

Interruption. SIGINT (Ctrl-C) stops launching points: the sequential loop stops, the pending
Dask futures are cancelled, results already finished on the workers are still taken, and the
local cluster is shut down. :func:`sweep` then raises :class:`SweepInterrupted` (a
``KeyboardInterrupt``) carrying the table of the finished points; ``sadacs sweep`` writes that
table (marked partial on stderr: how many of how many, and how to resume) and exits 130; it
ignores further Ctrl-Cs while it shuts the cluster down (at most ~10 s) and writes the table. A
SIGINT while a point is being recorded is deferred to the end of that record. The local
cluster's worker processes are started with SIGINT ignored (they inherit it), so that a Ctrl-C
sent to the whole process group reaches only the sweep, which stops them; a Ctrl-C in the few
seconds the local cluster takes to start is therefore lost (press it again).

Not covered by a digest: the code version and the caches (``--cache-dir``); a resumed sweep run
with other code mixes rows of both versions (pass ``--force`` after an upgrade).
"""
from __future__ import annotations

import contextlib
import datetime
import hashlib
import itertools
import json
import os
import signal
import tomllib
from pathlib import Path

import numpy as np

from .scenario import FILE_KEYS, ScenarioError, load_scenario

JOURNAL_FORMAT = "sadacs-sweep-journal"
JOURNAL_VERSION = 1
#: the CLI's journal of ``-o OUT``: ``OUT`` + this suffix, in the same folder
JOURNAL_SUFFIX = ".journal.jsonl"


class JournalMismatch(ValueError):
    """A journal that does not belong to this sweep's scenario, or no sweep journal at all."""


class SweepInterrupted(KeyboardInterrupt):
    """SIGINT during a sweep: ``table`` holds the finished points (original order), ``done`` of
    ``total``; ``journal`` is the journal path (None: not resumable)."""

    def __init__(self, table, done: int, total: int, journal=None):
        super().__init__(f"sweep interrupted: {done} of {total} points finished")
        self.table, self.done, self.total, self.journal = table, done, total, journal


def parse_vary(items: list[str]) -> list[tuple[str, list]]:
    out = []
    for item in items:
        if "=" not in item:
            raise ScenarioError(f"--vary {item!r}: expected KEY=[v1, v2, ...]")
        key, text = item.split("=", 1)
        try:
            vals = tomllib.loads(f"v = {text.strip()}")["v"]
        except tomllib.TOMLDecodeError as e:
            raise ScenarioError(f"--vary {key}: {text!r} is not a TOML array ({e})") from None
        if not isinstance(vals, list) or not vals:
            raise ScenarioError(f"--vary {key}: give a non-empty TOML array of values")
        out.append((key.strip(), vals))
    return out


def _toml(v) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, str):
        return '"' + v.replace('"', '\\"') + '"'
    if isinstance(v, list):
        return "[" + ", ".join(_toml(x) for x in v) + "]"
    return repr(v)


def _points(path, vary, overrides=(), variant=None):
    """(override list, loaded scenario) of every point; each validated now (ScenarioError)."""
    keys = [k for k, _ in vary]
    out = []
    for combo in itertools.product(*[v for _, v in vary]):
        ov = list(overrides) + [f"{k}={_toml(v)}" for k, v in zip(keys, combo)]
        out.append((ov, load_scenario(path, ov, variant)))
    return out


def points(path, vary, overrides=(), variant=None) -> list[list[str]]:
    """Override lists of every point; each is validated now (raises ScenarioError)."""
    return [ov for ov, _ in _points(path, vary, overrides, variant)]


#: plants shared by the points of sweeps in this process (a worker keeps its own): plant_key ->
#: (system, flexible models by exact configuration); the few most recent
_PLANTS: dict = {}
_PLANTS_MAX = 4


def _simulator(sc, cache_dir):
    """A simulator of ``sc`` on a shared plant: the points of a sweep that vary only loads,
    sampled gains, commands or the duration (one :func:`sadacs.simulate.plant_key`) share the
    built system and the flexible models of configurations an earlier point computed exactly
    (the initial one at least): each point's result is the one a run of its own gives."""
    from .simulate import Simulator, plant_key
    from .system import build_system
    key = plant_key(sc)
    hit = _PLANTS.pop(key, None)
    if hit is None:
        hit = (build_system(sc, cache_dir), {})
    _PLANTS[key] = hit
    while len(_PLANTS) > _PLANTS_MAX:
        _PLANTS.pop(next(iter(_PLANTS)))
    return Simulator(sc, cache_dir, system=hit[0], shared_modes=hit[1])


def run_point(path, overrides, variant, cache_dir=None, scenario=None) -> dict:
    """One sweep point: the fast solver, summarised. ``scenario``: the point's scenario already
    loaded (``load_scenario(path, overrides, variant)``, as the sweep's validation did), else
    loaded here."""
    sc = scenario if scenario is not None else load_scenario(path, overrides, variant)
    try:
        r = _simulator(sc, cache_dir).run(progress=False)
    except RuntimeError as e:        # a diverged point is a result, not a crash of the sweep
        return {"status": f"failed: {e}"}
    row = {"status": "ok"}
    for k in ("steps", "rhs_evals", "eigensolutions", "mode_updates", "setup_s", "loop_s"):
        row[k] = r.counters[k]
    for j, c in enumerate(r.columns):
        col = r.data[:, j]
        row[f"{c}.min"] = float(np.min(col))
        row[f"{c}.max"] = float(np.max(col))
        row[f"{c}.final"] = float(col[-1])
    return row


def run_points(path, points, variant, cache_dir=None, scenarios=None) -> list[dict]:
    """Several sweep points in one task (:func:`run_point` each, in order; ``scenarios``: theirs,
    loaded)."""
    scenarios = scenarios if scenarios is not None else [None] * len(points)
    return [run_point(path, ov, variant, cache_dir, sc) for ov, sc in zip(points, scenarios)]


#: the most points of one Dask task (~1 s of closed-loop-slew ci): what an interruption can lose
#: in flight per worker slot
CHUNK_MAX = 16


def chunk_size(n_points: int, slots: int) -> int:
    """Points per Dask task: about four tasks per worker slot (the load stays balanced while
    the last tasks finish), at most :data:`CHUNK_MAX`, at least 1."""
    return max(1, min(CHUNK_MAX, -(-n_points // (4 * max(1, slots)))))


# --- digests -------------------------------------------------------------------------------

def _canonical(obj) -> str:
    return json.dumps(obj, sort_keys=True, separators=(",", ":"), ensure_ascii=True, default=_json_default)


def _json_default(o):
    if hasattr(o, "item"):          # numpy scalars
        return o.item()
    if isinstance(o, Path):
        return str(o)
    raise TypeError(f"{type(o).__name__} is not JSON serialisable")


def _sha256_file(path) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for chunk in iter(lambda: f.read(1 << 20), b""):
            h.update(chunk)
    return h.hexdigest()


def _read_files(sc, memo: dict) -> dict:
    """{absolute path: sha256 (None: missing)} of the files a scenario's components read."""
    out = {}
    for c in sc.components.values():
        for k in FILE_KEYS.get(c.shape, ()):
            f = getattr(c, k, None)
            if f is None:
                continue
            p = str(Path(f).resolve())
            if p not in memo:
                memo[p] = _sha256_file(p) if Path(p).is_file() else None
            out[p] = memo[p]
    return out


def point_digest(scenario_sha256: str, variant, overrides, files: dict) -> str:
    """The identity of one point (module doc): sha256 of a canonical JSON of its inputs."""
    text = _canonical({"scenario_sha256": scenario_sha256, "variant": variant,
                       "overrides": list(overrides), "files": files})
    return hashlib.sha256(text.encode()).hexdigest()


# --- the journal ---------------------------------------------------------------------------

def default_journal(output) -> Path:
    """The CLI's journal of output ``OUT``: ``OUT.journal.jsonl`` in the same folder."""
    output = Path(output)
    return output.with_name(output.name + JOURNAL_SUFFIX)


class Journal:
    """An append-only, fsync'ed JSON Lines record of finished points (module doc), locked while
    open. ``entries``: digest -> the recorded entry, as loaded."""

    def __init__(self, path, header: dict, force: bool = False, log=None):
        self.path = Path(path)
        log = log or (lambda msg: None)
        if self.path.is_dir():
            raise JournalMismatch(f"journal {self.path}: is a directory")
        self.path.parent.mkdir(parents=True, exist_ok=True)
        existed = self.path.exists()
        self.fd = os.open(self.path, os.O_RDWR | os.O_CREAT | os.O_APPEND, 0o644)
        try:
            self._lock()
            self.entries = self._load(header, force, log)
            if not existed:
                self._fsync_dir()
        except BaseException:
            os.close(self.fd)
            self.fd = None
            if not existed:
                self.path.unlink(missing_ok=True)
            raise

    def _lock(self) -> None:
        try:
            import fcntl
        except ImportError:         # not POSIX: no lock
            return
        try:
            fcntl.flock(self.fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError:
            raise JournalMismatch(f"journal {self.path}: in use by another sweep (locked)") from None

    def _fsync_dir(self) -> None:
        try:
            dfd = os.open(self.path.parent, os.O_RDONLY)
        except OSError:
            return
        try:
            os.fsync(dfd)
        except OSError:
            pass
        finally:
            os.close(dfd)

    def _write(self, obj) -> None:
        data = (json.dumps(obj, default=_json_default) + "\n").encode()
        view = memoryview(data)
        while view:
            n = os.write(self.fd, view)
            view = view[n:]
        os.fsync(self.fd)

    def _load(self, header: dict, force: bool, log) -> dict:
        raw = b""
        os.lseek(self.fd, 0, os.SEEK_SET)
        while chunk := os.read(self.fd, 1 << 20):
            raw += chunk
        torn_header = b"\n" not in raw and raw.startswith(b'{"format": "' + JOURNAL_FORMAT.encode())
        if raw.strip() == b"" or torn_header:     # new, or killed while writing its header
            if raw:
                os.ftruncate(self.fd, 0)
            self._write(header)
            return {}
        lines = raw.split(b"\n")
        try:
            head = json.loads(lines[0])
        except ValueError:
            head = None
        if not isinstance(head, dict) or head.get("format") != JOURNAL_FORMAT:
            raise JournalMismatch(f"journal {self.path}: exists and is not a sadacs sweep journal; "
                                  f"refusing to touch it (give another -o or --journal)")
        why = []
        if head.get("version") != JOURNAL_VERSION:
            why.append(f"journal version {head.get('version')!r}, this sadacs writes {JOURNAL_VERSION}")
        if head.get("scenario_sha256") != header["scenario_sha256"]:
            why.append(f"it was made from other content of the scenario file ({head.get('scenario')}: sha256 "
                       f"{str(head.get('scenario_sha256'))[:12]}..., now {header['scenario_sha256'][:12]}...)")
        if head.get("variant") != header["variant"]:
            why.append(f"it was made with variant {head.get('variant')!r}, this sweep runs {header['variant']!r}")
        old_files = head.get("files") or {}
        changed = [p for p, d in header["files"].items() if p in old_files and old_files[p] != d]
        if changed:
            why.append("the content of files the scenario reads changed since: " + ", ".join(changed))
        if why and not force:
            raise JournalMismatch(f"journal {self.path} does not belong to this sweep: {'; '.join(why)}. "
                                  f"Pass --force to discard it and start over, or give another -o or --journal")
        if force:
            os.ftruncate(self.fd, 0)
            self._write(header)
            log(f"sweep: --force: discarded the journal {self.path}")
            return {}
        if lines[-1] != b"":        # a torn last line (killed during its write): drop it
            keep = len(raw) - len(lines[-1])
            os.ftruncate(self.fd, keep)
            os.fsync(self.fd)
            log(f"sweep: journal {self.path}: dropped a torn last line")
            lines = lines[:-1]
        entries, bad = {}, 0
        for ln in lines[1:]:
            if not ln.strip():
                continue
            try:
                e = json.loads(ln)
                d, row = e["digest"], e["row"]
                if not isinstance(d, str) or not isinstance(row, dict):
                    raise ValueError
            except (ValueError, KeyError, TypeError):
                bad += 1
                continue
            entries.setdefault(d, e)
        if bad:
            log(f"sweep: journal {self.path}: ignored {bad} unreadable line(s)")
        return entries

    def append(self, index: int, total: int, digest: str, overrides, row: dict) -> None:
        e = {"index": index, "of": total, "digest": digest, "overrides": list(overrides), "row": row}
        self._write(e)
        self.entries.setdefault(digest, e)

    def close(self, remove: bool = False) -> None:
        if self.fd is None:
            return
        if remove:
            self.path.unlink(missing_ok=True)
        os.close(self.fd)
        self.fd = None


# --- the sweep -----------------------------------------------------------------------------

class Sweep:
    """A planned sweep: every point validated and identified (digest), the journal (if any)
    opened and its finished points taken. :meth:`run` runs the rest; :meth:`table` is the
    table of the finished points in point order, at any time (also after an interruption).
    ``keep_foreign=False``: a journal holding points of another sweep is refused
    (:class:`JournalMismatch`) instead of its points ignored with a message."""

    def __init__(self, path, vary, overrides=(), variant=None, journal=None, force: bool = False,
                 log=None, keep_foreign: bool = True):
        self.path, self.vary, self.variant = path, vary, variant
        self.overrides = list(overrides)
        self.log = log or (lambda msg: None)
        self.keys = [k for k, _ in vary]
        planned = _points(path, vary, overrides, variant)
        self.points = [ov for ov, _ in planned]
        # the validated scenarios are the points' inputs: run as loaded (a point's scenario is
        # sent to its worker, 4 kB pickled, instead of parsed and validated there again)
        self.scenarios = [sc for _, sc in planned]
        self.total = len(self.points)
        self.scenario_sha256 = _sha256_file(path)
        memo: dict = {}
        files_per_point = [_read_files(sc, memo) for _, sc in planned]
        self.digests = [point_digest(self.scenario_sha256, variant, ov, f)
                        for ov, f in zip(self.points, files_per_point)]
        self.rows: dict[int, dict] = {}
        self.resumed = 0
        self.ran = 0
        self._critical = self._sigint_pending = False
        self._prev_handler = signal.default_int_handler
        self.journal = None
        self.foreign = 0            # finished points in the journal that are not in this sweep
        if journal is not None:
            files = {}
            for f in files_per_point:
                files.update(f)
            header = {"format": JOURNAL_FORMAT, "version": JOURNAL_VERSION, "scenario": str(path),
                      "scenario_sha256": self.scenario_sha256, "variant": variant, "files": files,
                      "overrides": self.overrides, "vary": [[k, v] for k, v in vary],
                      "points": self.total,
                      "created": datetime.datetime.now(datetime.timezone.utc).isoformat(timespec="seconds")}
            self.journal = Journal(journal, header, force, self.log)
            mine = set(self.digests)
            for i, d in enumerate(self.digests):
                if d in self.journal.entries:
                    self.rows[i] = self.journal.entries[d]["row"]
            self.resumed = len(self.rows)
            foreign = sum(1 for d in self.journal.entries if d not in mine)
            self.foreign = foreign
            if foreign and not keep_foreign:
                # refused before anything is said about resuming (the CLI: completing this sweep
                # would delete the journal, and the other sweep's points with it)
                jp = self.journal.path
                self.close()
                raise JournalMismatch(f"journal {jp} holds {foreign} finished point(s) of another sweep (another "
                                      f"--vary, fewer --vary values or another --set), which this one would "
                                      f"discard when it completes: rerun that sweep's command to finish it, give "
                                      f"this one another -o or --journal, or pass --force to discard them")
            if foreign:
                self.log(f"sweep: journal {self.journal.path}: ignored {foreign} point(s) that are not in "
                         f"this sweep (another --vary or --set)")
            if self.resumed:
                failed = sum(1 for r in self.rows.values() if r.get("status") != "ok")
                self.log(f"sweep: resuming from {self.journal.path}: {self.resumed} of {self.total} points "
                         f"already done ({self.resumed - failed} ok, {failed} failed, kept); "
                         f"running the other {self.total - self.resumed}")

    @property
    def pending(self) -> list[int]:
        return [i for i in range(self.total) if i not in self.rows]

    @property
    def done(self) -> int:
        return len(self.rows)

    def _record(self, i: int, row: dict) -> None:
        """Journal and keep one finished point; a SIGINT meanwhile is raised after it (the
        journal line and the table never disagree)."""
        if i in self.rows:
            return
        self._critical = True
        try:
            if self.journal is not None:
                self.journal.append(i, self.total, self.digests[i], self.points[i], row)
            self.rows[i] = row
            self.ran += 1
        finally:
            self._critical = False
        if self._sigint_pending:
            self._sigint_pending = False
            self._prev_handler(signal.SIGINT, None)

    def _on_sigint(self, signum, frame):
        if self._critical:
            self._sigint_pending = True
        else:
            self._prev_handler(signum, frame)

    def table(self):
        """The finished points, in point order: the varied values, then the row. A key whose
        values are all numbers gets them as numbers (a numeric Parquet column, not '1.0'
        strings); any other key its values' TOML text, as given."""
        import pandas as pd
        table = []
        nk = len(self.keys)
        numeric = [all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in vals)
                   for _, vals in self.vary]
        combos = list(itertools.product(*[v for _, v in self.vary]))       # the order of _points
        for i in sorted(self.rows):
            ov = self.points[i]
            vals = {k: combos[i][j] if numeric[j] else o.split("=", 1)[1]
                    for j, (k, o) in enumerate(zip(self.keys, ov[len(ov) - nk:]))}
            table.append({**vals, **self.rows[i]})
        return pd.DataFrame(table)

    def close(self, remove_journal: bool = False) -> None:
        if self.journal is not None:
            self.journal.close(remove=remove_journal)

    def run(self, workers: int = 1, scheduler: str | None = None, cache_dir=None, progress=True) -> None:
        """Run the pending points, journalling each as it finishes. KeyboardInterrupt (SIGINT)
        propagates after the finished points are recorded and the Dask futures cancelled."""
        pending = self.pending
        bar = None
        old_handler = None
        if _main_thread() and callable(signal.getsignal(signal.SIGINT)):
            # a SIGINT while a point is recorded is deferred to the end of the record; then the
            # previous handler (default: raise KeyboardInterrupt) runs. An ignored SIGINT stays so.
            old_handler = self._prev_handler = signal.getsignal(signal.SIGINT)
            signal.signal(signal.SIGINT, self._on_sigint)
        if progress:
            from tqdm import tqdm
            bar = tqdm(total=self.total, initial=self.done, unit="run", leave=False)
        try:
            if not pending:
                return
            if scheduler or workers > 1:
                self._run_dask(pending, workers, scheduler, cache_dir, bar)
            else:
                for i in pending:
                    self._record(i, run_point(self.path, self.points[i], self.variant, cache_dir,
                                              self.scenarios[i]))
                    if bar is not None:
                        bar.update(1)
        except KeyboardInterrupt:
            raise
        except BaseException as e:
            from .simulate import by_interrupt
            if by_interrupt(e):         # Ctrl-C inside compiled code (a SystemError): an interruption
                raise KeyboardInterrupt from e
            if self.journal is not None and self.done:
                self.log(f"sweep: stopped by an error after {self.done} of {self.total} points; the finished "
                         f"ones are in {self.journal.path}: rerun the same command to resume")
            raise
        finally:
            if old_handler is not None:
                signal.signal(signal.SIGINT, old_handler)
            if bar is not None:
                bar.close()

    def _run_dask(self, pending, workers, scheduler, cache_dir, bar) -> None:
        try:
            from distributed import Client, LocalCluster, as_completed
        except ImportError:
            raise SystemExit("sweep: --workers/--scheduler need Dask (pip install dask[distributed])") from None
        cluster = client = None
        futures = {}
        try:
            if scheduler:
                client = Client(scheduler)
            else:
                import logging
                # the worker processes inherit an ignored SIGINT: Ctrl-C (sent to the whole process
                # group) reaches this process only, which cancels and shuts the cluster down
                old = signal.signal(signal.SIGINT, signal.SIG_IGN) if _main_thread() else None
                try:
                    cluster = LocalCluster(n_workers=workers, threads_per_worker=1, processes=True,
                                           host="127.0.0.1", dashboard_address=None,
                                           silence_logs=logging.ERROR)
                finally:
                    if old is not None:
                        signal.signal(signal.SIGINT, old)
                client = Client(cluster)
            # points go out in chunks (a few per worker slot, at most CHUNK_MAX): one task per point
            # cost the scheduler, which runs in this process and shares the cores with the local
            # workers, a third of a 2-worker sweep's throughput (closed-loop-slew ci: 15.5 points/s
            # against 10 on one process); a chunk is journalled as soon as it returns
            slots = workers if not scheduler else max(1, sum(client.nthreads().values()))
            size = chunk_size(len(pending), slots)
            for c in range(0, len(pending), size):
                idx = pending[c:c + size]
                f = client.submit(run_points, self.path, [self.points[i] for i in idx], self.variant, cache_dir,
                                  [self.scenarios[i] for i in idx], pure=False)
                futures[f] = idx
            for f in as_completed(list(futures)):
                rows = f.result()
                idx = futures[f]
                # the chunk leaves the pending set only once all its rows are recorded: a SIGINT
                # raised after one of them (_record) leaves the others to _harvest
                for i, row in zip(idx, rows, strict=True):
                    self._record(i, row)
                del futures[f]
                f.release()
                if bar is not None:
                    bar.update(len(idx))
        except BaseException:
            interrupted = True
            if futures and client is not None:
                self._harvest(client, futures, bar)
            raise
        else:
            interrupted = False
        finally:
            # torn down with tasks in flight (an interruption), Dask's and tornado's event loops
            # may log the cancelled callbacks' tracebacks: expected, and not the user's business
            with _quiet_logs(("distributed", "tornado", "asyncio")) if interrupted else contextlib.nullcontext():
                if client is not None:
                    try:
                        client.close(timeout=10)
                    except Exception:
                        pass
                if cluster is not None:
                    try:
                        cluster.close(timeout=10)
                    except Exception:
                        pass

    def _harvest(self, client, futures: dict, bar) -> None:
        """After an interruption: keep the results already finished, cancel the rest."""
        try:
            for f, idx in list(futures.items()):
                if f.status == "finished":
                    try:
                        for i, row in zip(idx, f.result(timeout=5), strict=True):
                            self._record(i, row)
                        if bar is not None:
                            bar.update(len(idx))
                    except Exception:
                        pass
            client.cancel([f for f in futures if f.status != "finished"])
        except BaseException:       # a second Ctrl-C: give up harvesting
            pass


@contextlib.contextmanager
def _quiet_logs(names):
    """Loggers ``names`` at CRITICAL within the block (their levels restored after)."""
    import logging
    loggers = [logging.getLogger(n) for n in names]
    levels = [lg.level for lg in loggers]
    for lg in loggers:
        lg.setLevel(logging.CRITICAL)
    try:
        yield
    finally:
        for lg, lv in zip(loggers, levels):
            lg.setLevel(lv)


def _main_thread() -> bool:
    import threading
    return threading.current_thread() is threading.main_thread()


def sweep(path, vary, overrides=(), variant=None, workers: int = 1, scheduler: str | None = None,
          cache_dir=None, progress=True, journal=None, force: bool = False, log=None):
    """Run every point; returns a pandas DataFrame (one row per point, in point order).

    ``journal`` (a path): record each finished point there and skip the points already in it
    (module doc); the journal is left in place. ``force``: discard a journal of another sweep
    (or this one) and run everything. SIGINT raises :class:`SweepInterrupted` with the table of
    the finished points. ``log``: a callable taking the messages (resume counts, ignored lines)."""
    s = Sweep(path, vary, overrides, variant, journal=journal, force=force, log=log)
    try:
        s.run(workers=workers, scheduler=scheduler, cache_dir=cache_dir, progress=progress)
    except SweepInterrupted:
        raise
    except KeyboardInterrupt:
        raise SweepInterrupted(s.table(), s.done, s.total, s.journal.path if s.journal else None) from None
    finally:
        s.close()
    return s.table()
