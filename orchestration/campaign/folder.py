"""A campaign folder's entries, and the link rule applied to them.

``odin-cosim sweep --out OUT`` writes (:mod:`.executor`)::

    .sweep.lock, sweep.toml, campaign.json, summary.parquet, summary.csv, report/
    runs/<run_id>/     run.json, scenario.toml, timeseries.parquet, ... (a run folder)
                       + task.json, metrics.json, worker.log
    timeseries/run_id=<run_id>/part-0.parquet    the dataset (:mod:`.dataset`)

:func:`open_campaign` opens ``OUT`` by the link rule
(:mod:`orchestration.core.folders`) and refuses it, before the campaign changes anything,
if one of these entries is a link or of another kind: the campaign's own files, ``runs/``
and the run folder of every run of the campaign (with each one's entries,
:func:`orchestration.core.results.open_run_folder`), and anything in the dataset
``timeseries/`` (the campaign's through and through: a link or a special file there is
refused, other stray entries are removed when the dataset is rebuilt) or in ``report/``
(files only).
Entries the campaign does not use are left alone.
"""

from __future__ import annotations

from collections.abc import Iterable
from pathlib import Path

from ..core.folders import DIR, FILE, EntryLock, Folder, FolderError
from ..core.results import is_temp, open_run_folder
from ..errors import ConfigError

LOCK = ".sweep.lock"
RUNS = "runs"
DATASET = "timeseries"
REPORT = "report"
#: The campaign's own entries of OUT and their kinds.
CAMPAIGN_ENTRIES = {LOCK: FILE, "sweep.toml": FILE, "campaign.json": FILE, "summary.parquet": FILE,
                    "summary.csv": FILE, RUNS: DIR, DATASET: DIR, REPORT: DIR}
#: What a campaign adds to each of its run folders.
RUN_EXTRAS = {"task.json": FILE, "metrics.json": FILE, "worker.log": FILE}


def check_campaign(folder: Folder, run_ids: Iterable[str] = ()) -> None:
    """Refuse (FolderError naming the entry) a campaign folder that breaks the link rule
    (module docstring); ``run_ids``: the runs of the campaign (their folders are checked)."""
    folder.check(CAMPAIGN_ENTRIES, patterns=[(is_temp, FILE)])
    if folder.is_dir(RUNS):
        with folder.child(RUNS) as runs:
            for rid in run_ids:
                kind = runs.kind(rid)
                if kind is None:
                    continue
                if kind != DIR:
                    raise FolderError(f"{runs.path_of(rid)}: is a {kind}, where the campaign keeps "
                                      f"the run's folder; the campaign folder is refused (the tool "
                                      f"never follows a link it did not create): remove it")
                with runs.child(rid) as run:
                    open_run_folder(run, extra=RUN_EXTRAS).close()
    if folder.is_dir(DATASET):
        with folder.child(DATASET) as ds:
            ds.check_tree()
    if folder.is_dir(REPORT):
        with folder.child(REPORT) as rep:
            rep.check_all(FILE)


def open_campaign(out: str | Path, run_ids: Iterable[str] = (), *, create: bool = False) -> Folder:
    """The campaign folder ``out``, opened and checked (:func:`check_campaign`)."""
    folder = Folder.open(out, create=create, label="--out")
    try:
        check_campaign(folder, run_ids)
    except BaseException:
        folder.close()
        raise
    return folder


def open_run(out: Folder, run_id: str, *, create: bool = False) -> Folder:
    """The folder of run ``run_id`` of an open campaign folder (``runs/<run_id>``), checked."""
    with out.child(RUNS, create=create) as runs, runs.child(run_id, create=create) as run:
        return open_run_folder(run, extra=RUN_EXTRAS)


def campaign_lock(folder: Folder) -> EntryLock:
    """``OUT/.sweep.lock``: one ``odin-cosim sweep`` at a time on a campaign folder."""

    def busy(holder: str) -> Exception:
        return ConfigError(f"{folder.path}: another 'odin-cosim sweep' is running on this campaign "
                           f"folder{holder}; wait for it, or choose another --out")

    return EntryLock(folder, LOCK, busy)
