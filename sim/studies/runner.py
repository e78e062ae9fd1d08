"""Run many independent cases: locally, in worker processes, or on a Dask cluster.

A study is a list of cases (plain dicts: ``case_id``, config ``overrides``, ``meta`` columns,
optional ready-made maneuver designs). Every finished case is appended at once to
``rows.jsonl`` in the output directory, so a study that is killed loses at most the cases
in flight, and ``resume=True`` runs only what is missing. A case that raises is recorded
with its error; a case that kills its worker process is re-run alone, and recorded as
crashed if it kills that one too. The final table is in case order, not completion order,
so the same study gives the same table however it was run.
"""

from __future__ import annotations

import json
import math
import os
from collections.abc import Callable, Iterable, Iterator
from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait
from concurrent.futures.process import BrokenProcessPool
from multiprocessing import get_context
from pathlib import Path

import pandas as pd
from tqdm import tqdm

ROWS_FILE = "rows.jsonl"
MANIFEST_FILE = "study.json"
# Summary keys copied into every study row.
SUMMARY_COLUMNS = ("landed", "touched_down", "touchdown_speed_mps",
                   "touchdown_vertical_speed_mps", "touchdown_horizontal_speed_mps",
                   "touchdown_pitch_deg", "touchdown_fpa_deg", "vd_start_time_s",
                   "vd_start_altitude_m", "vd_start_speed_mps", "vd_start_pitch_deg",
                   "vd_start_fpa_deg", "vd_start_horizontal_speed_mps", "fit_error",
                   "identified_engine", "fuel_used_kg", "throttle_clip_fraction",
                   "allocator_fallbacks", "flight_time_s", "nav_position_error_m",
                   "nav_velocity_error_mps", "nav_altitude_error_m")


class StudyError(ValueError):
    """A study request that cannot be run as asked (the message says what to change)."""


def fly_case(case: dict, config: str | None = None, extra=()) -> dict:
    """Fly one study case and return its table row (never raises for a case's own error).

    Parameters
    ----------
    case : dict
        ``case_id``, ``overrides`` (``section.key=value`` strings), ``meta`` (columns copied
        into the row) and optionally ``maneuver``: the ready-made ``MultisineDesign`` the
        lander carries (a study designs each maneuver once, not once per case).
    config : str, optional
        Scenario TOML that the overrides apply to (default: built-in).
    extra : sequence of str
        Summary keys to copy into the row beyond :data:`SUMMARY_COLUMNS`.
    """
    from sim.config import load_scenario
    from sim.run import Simulation

    row = {"case_id": case["case_id"], **case.get("meta", {})}
    try:
        res = Simulation(load_scenario(config, case["overrides"]), history=False,
                         maneuver=case.get("maneuver")).run()
        for k in (*SUMMARY_COLUMNS, *extra):
            row[k] = res.summary.get(k, math.nan)
        row["locked_out_engines"] = ",".join(map(str, res.summary["locked_out_engines"]))
        row["adaptation_status"] = res.summary["adaptation_status"]
        row["error"] = ""
    except Exception as exc:  # recorded with the case; the study goes on
        row.update(landed=False, error=f"{type(exc).__name__}: {exc}")
    return row


def _clean(v):
    if isinstance(v, float) and math.isnan(v):
        return None
    if hasattr(v, "item"):  # numpy scalar
        return _clean(v.item())
    return v


def repair_rows(out_dir: str | Path) -> int:
    """Cut a torn last line (a kill mid-write) off ``rows.jsonl``; returns bytes cut.

    Every row is written with one ``write`` of a whole line, so only the last line can be
    incomplete, and it has no newline. Left in place, the next row would be appended to
    it and both lost.
    """
    path = Path(out_dir) / ROWS_FILE
    if not path.exists():
        return 0
    data = path.read_bytes()
    if not data or data.endswith(b"\n"):
        return 0
    keep = data.rfind(b"\n") + 1
    with open(path, "r+b") as f:
        f.truncate(keep)
    return len(data) - keep


def read_rows(out_dir: str | Path) -> dict[str, dict]:
    """Rows recorded so far, by case id (a torn last line from a kill is ignored).

    Raises
    ------
    StudyError
        If a complete line is not a JSON row with a ``case_id``.
    """
    path = Path(out_dir) / ROWS_FILE
    rows: dict[str, dict] = {}
    if not path.exists():
        return rows
    try:
        text = path.read_text()
    except (OSError, UnicodeDecodeError) as exc:
        raise StudyError(f"{path}: cannot be read ({exc})") from None
    lines = text.split("\n")
    torn = lines.pop()  # "" after a final newline, else a line cut by a kill
    for i, line in enumerate(lines, 1):
        if not line.strip():
            continue
        try:
            row = json.loads(line)
        except json.JSONDecodeError:
            row = None
        if not isinstance(row, dict) or not isinstance(row.get("case_id"), str):
            raise StudyError(f"{path} line {i} is not a study row (JSON with a case_id); "
                             "remove that line to resume, or choose another --out")
        rows[row["case_id"]] = row  # a re-run (retry) supersedes the earlier row
    del torn
    return rows


def append_row(path: Path, row: dict) -> None:
    """Append one row as one ``write`` of a whole line (O_APPEND), then fsync-free flush:
    a kill leaves the file either without the line or with all of it."""
    line = (json.dumps({k: _clean(v) for k, v in row.items()}) + "\n").encode()
    fd = os.open(path, os.O_WRONLY | os.O_APPEND | os.O_CREAT, 0o644)
    try:
        os.write(fd, line)
    finally:
        os.close(fd)


def no_text(df: pd.DataFrame, col: str) -> pd.Series:
    """Rows whose text column ``col`` is empty or missing (all of them without the column):
    a ``*_reason`` that was not given."""
    if col not in df:
        return pd.Series(True, index=df.index)
    return df[col].isna() | (df[col].astype(object) == "")


def study_engines(engines, config, overrides) -> tuple[int, ...]:
    """The engines a study fails: ``engines`` if given (each checked against the
    scenario's vehicle), else every engine of that vehicle."""
    from sim.config import load_scenario

    n = load_scenario(config, list(overrides)).vehicle.n_engines
    bad = [e for e in engines if not 1 <= e <= n]
    if bad:
        raise StudyError(f"--engines {bad[0]}: must be in [1, {n}] (the vehicle's engines)")
    return tuple(engines) if engines else tuple(range(1, n + 1))


def refuse_owned_overrides(overrides, owned: tuple[str, ...], study: str) -> None:
    """A ``--set`` of a key the study itself sets per case would relabel every case
    (``--set failure.engine=0`` in compare); refuse it.

    ``owned`` holds dotted keys (``failure.engine``) or section prefixes (``imu.``).
    """
    for item in overrides or ():
        key = item.partition("=")[0].strip()
        for o in owned:
            if key == o or (o.endswith(".") and key.startswith(o)):
                raise StudyError(f"--set {key}: the {study} study sets this itself in every "
                                 f"case; it cannot be overridden (keys it owns: "
                                 f"{', '.join(owned)})")


def _error_row(case: dict, message: str) -> dict:
    return {"case_id": case["case_id"], **case.get("meta", {}), "landed": False,
            "error": message}


def _safe(case_fn: Callable, case: dict, config) -> dict:
    """``case_fn`` with any exception turned into the case's error row.

    The case runs on one BLAS thread: a multi-threaded BLAS sums in a different order than
    a single-threaded one (Dask workers start single-threaded), and the rows of a study must
    be the same to the last bit however it is run.
    """
    from threadpoolctl import threadpool_limits

    try:
        with threadpool_limits(limits=1, user_api="blas"):
            return case_fn(case, config)
    except Exception as exc:
        return _error_row(case, f"{type(exc).__name__}: {exc}")


def _exit_with_parent(parent_pid: int) -> None:
    """Worker initializer: end this worker when the study process is gone.

    A study killed with SIGKILL cannot shut its pool down; its spawned workers then wait
    on their call queue for ever. A daemon thread polls the parent and exits.
    """
    import signal
    import threading
    import time

    signal.signal(signal.SIGINT, signal.SIG_IGN)  # Ctrl-C is the parent's to handle

    def watch():
        while True:
            if os.getppid() != parent_pid:
                os._exit(3)
            time.sleep(0.5)

    threading.Thread(target=watch, daemon=True).start()


def _pool(workers: int) -> ProcessPoolExecutor:
    # spawn: workers start clean (no forked solver or plotting state), as on any OS.
    return ProcessPoolExecutor(max_workers=workers, mp_context=get_context("spawn"),
                               initializer=_exit_with_parent, initargs=(os.getpid(),))


def _shutdown(ex: ProcessPoolExecutor) -> None:
    """Stop a pool now: cancel what has not started, end the workers."""
    procs = list((getattr(ex, "_processes", None) or {}).values())
    for proc in procs:
        if proc.is_alive():
            proc.terminate()
    ex.shutdown(wait=False, cancel_futures=True)


def _run_local(todo: list[dict], workers: int, config, case_fn) -> Iterator[dict]:
    if workers == 1:
        for case in todo:
            yield _safe(case_fn, case, config)
        return
    pending = list(reversed(todo))
    suspects: list[dict] = []
    while pending:
        # At most `workers` cases in flight: when a worker dies, only those are suspects.
        ex = _pool(workers)
        try:
            running = {}
            broken = False
            while (pending or running) and not broken:
                while pending and len(running) < workers:
                    try:
                        fut = ex.submit(_safe, case_fn, pending[-1], config)
                    except BrokenProcessPool:
                        # A worker died since the last wait: the case never ran; it waits
                        # for the next pool (the ones in flight are the suspects).
                        broken = True
                        break
                    running[fut] = pending.pop()
                if broken:
                    break
                done, _ = wait(running, return_when=FIRST_COMPLETED)
                for fut in done:
                    case = running.pop(fut)
                    try:
                        yield fut.result()
                    except BrokenProcessPool:
                        suspects.append(case)
                        broken = True
            suspects.extend(running.values())
        except BaseException:  # Ctrl-C, or the consumer stopped: end the workers now
            _shutdown(ex)
            raise
        ex.shutdown(wait=True)
        # Re-run each suspect alone, so that one bad case cannot take others down.
        for case in suspects:
            with _pool(1) as solo:
                try:
                    yield solo.submit(_safe, case_fn, case, config).result()
                except BrokenProcessPool as exc:
                    yield _error_row(case, f"worker process died: {exc}")
        suspects = []


DASK_CONNECT_TIMEOUT_S = 10.0


def connect_dask(address: str):
    """A Dask client for ``address``, or a one-line :class:`StudyError` within
    ``DASK_CONNECT_TIMEOUT_S`` when nothing answers there."""
    from dask.distributed import Client

    try:
        return Client(address, timeout=f"{DASK_CONNECT_TIMEOUT_S:g}s")
    except (OSError, TimeoutError, ValueError) as exc:
        raise StudyError(f"--dask {address}: no Dask scheduler answered within "
                         f"{DASK_CONNECT_TIMEOUT_S:g} s ({type(exc).__name__}); start one "
                         "(dask scheduler) or drop --dask to run locally") from None


def _run_dask(todo: list[dict], address: str, config, case_fn) -> Iterator[dict]:
    from dask.distributed import as_completed

    with connect_dask(address) as client:
        futures = {client.submit(_safe, case_fn, c, config, pure=False): c for c in todo}
        for fut in as_completed(futures):
            try:
                yield fut.result()
            except Exception as exc:  # e.g. KilledWorker after the cluster's retries
                yield _error_row(futures[fut], f"{type(exc).__name__}: {exc}")
            fut.release()


def map_parallel(fn: Callable, items: list, workers: int | None = None,
                 dask_address: str | None = None, desc: str = "",
                 progress: bool = True, on_result: Callable | None = None) -> list:
    """``[fn(x) for x in items]`` on local processes or a Dask cluster, in order, with a
    progress bar; ``on_result(item, result)`` is called as each one arrives (to save it)."""
    workers = workers or os.cpu_count() or 1
    bar = dict(total=len(items), desc=desc, disable=not progress)

    def collect(results):
        out = []
        for x, r in zip(items, tqdm(results, **bar), strict=True):
            if on_result is not None:
                on_result(x, r)
            out.append(r)
        return out

    if dask_address:
        with connect_dask(dask_address) as client:
            return collect(f.result() for f in client.map(fn, items, pure=False))
    if workers == 1 or len(items) <= 1:
        return collect(fn(x) for x in items)
    ex = _pool(min(workers, len(items)))
    try:
        out = collect(ex.map(fn, items))
    except BaseException:
        _shutdown(ex)
        raise
    ex.shutdown(wait=True)
    return out


def run_study(name: str, cases: list[dict], out_dir: str | Path, params: dict, *,
              config: str | None = None, workers: int | None = None,
              dask_address: str | None = None, resume: bool = False,
              retry_errors: bool = False, case_fn: Callable = fly_case,
              progress: bool = True) -> pd.DataFrame:
    """Run every case of a study and return the table, one row per case in case order.

    Parameters
    ----------
    name : str
        Study name (progress bar, manifest).
    cases : list of dict
        See :func:`fly_case`; case ids must be unique.
    out_dir : path
        Gets ``rows.jsonl`` (written as cases finish) and ``study.json`` (the parameters).
    params : dict
        The study's parameters; a resume must be asked with the same ones.
    config : str, optional
        Scenario TOML every case starts from.
    workers : int, optional
        Local worker processes (default: all cores). Ignored with ``dask_address``.
    dask_address : str, optional
        Scheduler address of a running Dask cluster.
    resume : bool
        Keep the rows already in ``out_dir`` and run only the missing cases.
    retry_errors : bool
        With ``resume``, also re-run cases recorded with an error.
    case_fn : callable
        ``case_fn(case, config) -> row`` (default :func:`fly_case`).
    """
    ids = [c["case_id"] for c in cases]
    if len(set(ids)) != len(ids):
        raise StudyError("case ids must be unique")
    out = Path(out_dir)
    if out.exists() and not out.is_dir():
        raise StudyError(f"--out {out}: is a file, not a directory")
    if dask_address:
        connect_dask(dask_address).close()  # fail now, before any folder is made
    manifest = {"study": name, "params": params, "config": config, "n_cases": len(cases)}
    man_path = out / MANIFEST_FILE
    done = read_rows(out)
    if done and not resume:
        raise StudyError(f"{out} already holds {len(done)} rows of a study: pass --resume to "
                         "complete it, or choose another --out")
    if resume and done and not man_path.exists():
        raise StudyError(f"--resume: {out} has rows but no {MANIFEST_FILE}, so its "
                         "parameters cannot be checked; choose another --out")
    if resume and man_path.exists():
        try:
            old = json.loads(man_path.read_text())
        except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
            raise StudyError(f"--resume: {man_path} is not a study manifest ({exc}); "
                             "choose another --out") from None
        if old != json.loads(json.dumps(manifest)):
            got = old.get("params") if isinstance(old, dict) else old
            raise StudyError(f"--resume: {man_path} was written by a study with other "
                             f"parameters ({got}); use the same ones or another --out")
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise StudyError(f"--out {out}: cannot be created ({exc.strerror or exc})") from None
    repair_rows(out)
    man_path.write_text(json.dumps(manifest, indent=2) + "\n")
    if retry_errors:
        done = {k: r for k, r in done.items() if not r.get("error")}
    todo = [c for c in cases if c["case_id"] not in done]
    workers = workers or os.cpu_count() or 1
    if dask_address:
        rows: Iterable[dict] = _run_dask(todo, dask_address, config, case_fn)
    else:
        rows = _run_local(todo, workers, config, case_fn)
    wanted = set(ids)
    failed = sum(bool(r.get("error")) for k, r in done.items() if k in wanted)
    rows_path = out / ROWS_FILE
    try:
        with tqdm(total=len(cases), initial=len(cases) - len(todo), desc=f"study {name}",
                  unit="case", disable=not progress) as bar:
            bar.set_postfix(failed=failed)
            for row in rows:
                append_row(rows_path, row)
                failed += bool(row.get("error"))
                bar.set_postfix(failed=failed)
                bar.update()
    except KeyboardInterrupt:
        close = getattr(rows, "close", None)
        if close is not None:
            close()  # ends the workers
        raise StudyInterrupted(
            f"interrupted: the finished cases are in {rows_path}; run the same command "
            "with --resume to complete the study") from None
    recorded = read_rows(out)
    missing = [i for i in ids if i not in recorded]
    if missing:
        raise StudyError(f"{len(missing)} of {len(ids)} cases have no row in {rows_path} "
                         f"(first: {missing[0]}); run again with --resume")
    return results_frame(out, ids)


class StudyInterrupted(StudyError):
    """A study stopped by Ctrl-C; its message says where the partial results are."""


def results_frame(out_dir: str | Path, case_ids: list[str]) -> pd.DataFrame:
    """The recorded rows of ``case_ids`` as a table in that order (missing ones absent)."""
    rows = read_rows(out_dir)
    df = pd.DataFrame([rows[i] for i in case_ids if i in rows])
    if "error" in df:
        df["error"] = df["error"].astype(object).fillna("")
    if "landed" in df:
        df["landed"] = df["landed"].fillna(False).astype(bool)
    return df
