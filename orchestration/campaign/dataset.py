"""What a resume may keep, and the campaign's parquet dataset of complete runs.

**Verification** (:func:`verify_run`): a run a resume would keep (``metrics.json`` says
``complete`` or ``failed``) is checked first, without reading its data pages:

- ``run.json`` is readable JSON, names the run (``scenario`` = the run id) and has the
  status of ``metrics.json``;
- for a complete run, ``timeseries.parquet`` opens with pyarrow (footer, schema), every
  column chunk the footer lists lies inside the file, and its row count equals
  ``metrics.json``'s ``samples`` and ``run.json``'s ``rows``.

A truncated or half-copied file fails the first check (its footer is gone), a file of
another attempt the row count. A run that fails is run again; the reason goes into its
summary row (``rerun_reason``).

**The dataset** ``OUT/timeseries/run_id=<id>/part-0.parquet`` is a *hard link* to the
run's ``timeseries.parquet``. The run writer never rewrites a file in place: it writes a
temporary file and renames it over the old one (``os.replace``), so a hard link is a
consistent snapshot of the run's file at the time it was linked, costs no space and needs
no copying. What a hard link cannot protect against, and how we handle it:

- the run's file is *replaced* later (a re-run, ``odin-cosim recover`` or ``resume`` in the
  run directory): the link keeps the old inode. :func:`rebuild_dataset`, at the start of
  every campaign invocation, re-links every kept run whose entry is not the same file
  (``os.path.samefile``), and a run process replaces its entry when it completes.
- the file is damaged *in place* by something else (a disk error, a user's ``truncate``):
  both names show the damage. The verification above catches it at the next resume;
  the run is re-run and its entry replaced.

Where hard links are impossible (another file system, a file system without them) the
entry is a reflink (copy-on-write clone, btrfs/XFS) or, failing that, a full copy. Every
entry is created under a temporary name and renamed into place, so a reader never sees a
missing or half-written entry; entries of runs that are not complete and verified are
removed.
"""

from __future__ import annotations

import json
import os
import shutil
from pathlib import Path
from typing import Any

RUN_SERIES = "timeseries.parquet"
DATASET = "timeseries"
PART = "part-0.parquet"


def read_json(path: Path) -> dict | None:
    """A JSON object from ``path``, or None if missing or unreadable."""
    try:
        data = json.loads(Path(path).read_text())
    except (OSError, ValueError):
        return None
    return data if isinstance(data, dict) else None


def parquet_rows(path: Path) -> int:
    """Rows of a parquet file, from its footer; ``ValueError`` saying why if it is damaged.

    Checks the footer and that every column chunk it lists lies inside the file (a
    file cut short, or whose footer belongs to other data, fails); data pages are not
    decompressed.
    """
    import pyarrow.parquet as pq

    path = Path(path)
    try:
        size = path.stat().st_size
        md = pq.ParquetFile(path).metadata
    except FileNotFoundError:
        raise ValueError(f"{path.name} is missing") from None
    except Exception as exc:  # pyarrow raises ArrowInvalid, OSError, ...
        raise ValueError(f"{path.name} is unreadable ({type(exc).__name__}: {exc})") from None
    for i in range(md.num_row_groups):
        rg = md.row_group(i)
        for j in range(rg.num_columns):
            cc = rg.column(j)
            start = cc.dictionary_page_offset if cc.has_dictionary_page else cc.data_page_offset
            if start is None or start < 4 or start + cc.total_compressed_size > size:
                raise ValueError(f"{path.name}: row group {i}, column {cc.path_in_schema!r} lies "
                                 f"outside the file ({size} bytes)")
    return md.num_rows


def verify_run(run_dir: Path, row: dict) -> str | None:
    """None if the run of ``row`` (its ``metrics.json``) may be kept, else why not."""
    run_dir = Path(run_dir)
    status = row.get("status")
    meta = read_json(run_dir / "run.json")
    if meta is None:
        return "run.json is missing or unreadable"
    if meta.get("scenario") not in (None, row.get("run_id")):
        return f"run.json is of run {meta.get('scenario')!r}, not {row.get('run_id')!r}"
    if meta.get("status") != status:
        return f"run.json says {meta.get('status')!r}, metrics.json {status!r}"
    if status != "complete":
        return None
    try:
        rows = parquet_rows(run_dir / RUN_SERIES)
    except ValueError as exc:
        return str(exc)
    expected = [(k, v) for k, v in (("metrics.json samples", row.get("samples")),
                                    ("run.json rows", meta.get("rows"))) if v is not None]
    if not expected:
        return "neither metrics.json nor run.json records the number of rows"
    for label, n in expected:
        if n != rows:
            return f"{RUN_SERIES} has {rows} rows, {label} says {n}"
    return None


# --------------------------------------------------------------------------- dataset links


def _clone(src: Path, dst: Path) -> None:
    """``dst`` a copy of ``src``: a reflink where the file system can (FICLONE), else a copy."""
    try:
        import fcntl

        FICLONE = 0x40049409
        with open(src, "rb") as fs, open(dst, "wb") as fd:
            fcntl.ioctl(fd.fileno(), FICLONE, fs.fileno())
        return
    except (OSError, ImportError, AttributeError):
        pass
    shutil.copyfile(src, dst)


def link_entry(run_file: Path, entry: Path) -> str:
    """Make ``entry`` the run's file (hard link, else reflink or copy), atomically.

    Returns how: ``"link"`` or ``"copy"``.
    """
    entry.parent.mkdir(parents=True, exist_ok=True)
    tmp = entry.with_name(f".{entry.name}.{os.getpid()}.tmp")
    tmp.unlink(missing_ok=True)
    try:
        try:
            os.link(run_file, tmp)
            how = "link"
        except OSError:
            _clone(run_file, tmp)
            how = "copy"
        os.replace(tmp, entry)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise
    return how


def entry_is_current(run_file: Path, entry: Path) -> bool:
    """``entry`` is the run's file: the same inode, or a copy of equal size and footer."""
    try:
        if os.path.samefile(run_file, entry):
            return True
        a, b = run_file.stat().st_size, entry.stat().st_size
    except OSError:
        return False
    if a != b:
        return False
    n = min(a, 1 << 16)
    with open(run_file, "rb") as fa, open(entry, "rb") as fb:
        fa.seek(a - n)
        fb.seek(b - n)
        return fa.read(n) == fb.read(n)


def entry_path(out: Path, run_id: str) -> Path:
    return Path(out) / DATASET / f"run_id={run_id}" / PART


def rebuild_dataset(out: Path, keep: set[str]) -> dict[str, Any]:
    """Make ``OUT/timeseries`` hold exactly one current entry per run id of ``keep``.

    ``keep``: the complete, verified runs. Entries of other runs (not complete, failed
    verification, not part of this campaign) and stray files are removed; missing or
    outdated entries are (re)linked. Returns the counts (``kept``, ``linked``, ``removed``).
    """
    root = Path(out) / DATASET
    root.mkdir(parents=True, exist_ok=True)
    removed = linked = 0
    for d in list(root.iterdir()):
        rid = d.name[len("run_id="):] if d.name.startswith("run_id=") else None
        if rid is None or rid not in keep or not d.is_dir() or d.is_symlink():
            if d.is_dir() and not d.is_symlink():
                shutil.rmtree(d, ignore_errors=True)
            else:
                d.unlink(missing_ok=True)
            removed += 1
            continue
        for f in d.iterdir():
            if f.name != PART:
                if f.is_dir() and not f.is_symlink():
                    shutil.rmtree(f, ignore_errors=True)
                else:
                    f.unlink(missing_ok=True)
    for rid in sorted(keep):
        run_file = Path(out) / "runs" / rid / RUN_SERIES
        entry = entry_path(out, rid)
        if not entry_is_current(run_file, entry):
            link_entry(run_file, entry)
            linked += 1
    return {"kept": len(keep), "linked": linked, "removed": removed}
