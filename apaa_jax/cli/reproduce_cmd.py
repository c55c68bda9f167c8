"""``reproduce``: re-run the seeds of a recorded result alone and say, per seed, whether
they come out bit-identical (:mod:`apaa_jax.workflows.reproduce`)."""

from __future__ import annotations

from apaa_jax.cli.common import UsageError
from apaa_jax.training.numerics import apply_profile, default_profile
from apaa_jax.workflows.reproduce import (
    RecordError,
    exit_status,
    format_table,
    load_record,
    reproduce,
)


def run_reproduce(args) -> int:
    """Exit status 0 if every chosen seed is bit-identical; 3 if some are not, on another
    setup, but every one is consistent with the recorded seeds' distribution; 1 if one is
    inconsistent (or differs on the recorded setup); 2 for a file without the record
    (:func:`~apaa_jax.workflows.reproduce.judge`)."""
    try:
        record = load_record(args.file)
        _apply_numerics(record, args.numerics)
        rows = reproduce(record, seeds=args.seeds, algos=args.algos, out_dir=args.out,
                         progress=not args.no_progress)
    except RecordError as err:
        raise UsageError(str(err)) from None
    if record.get("command"):
        print("recorded command: python experiments/run.py " + " ".join(record["command"]))
    print(format_table(rows))
    same = sum(r["identical"] for r in rows)
    consistent = sum(r["verdict"] == "consistent" for r in rows)
    print(f"{same} of {len(rows)} seed runs bit-identical to '{record['source']}'"
          + (f", {consistent} more statistically consistent with it" if consistent else ""))
    return exit_status(rows)


def _apply_numerics(record: dict, chosen: str | None) -> None:
    """Re-run under the record's numerics profile unless ``--numerics`` says otherwise (a
    result is reproduced bit for bit only under the profile that made it)."""
    recorded = {(run.get("provenance") or {}).get("numerics") for run in record["runs"].values()}
    recorded.discard(None)
    recorded.discard("custom")
    if chosen is None and len(recorded) == 1:
        chosen = recorded.pop()
        if chosen != "native":
            print(f"the record was computed under --numerics {chosen}: re-running under it")
    try:
        apply_profile(chosen or default_profile())
    except ValueError as err:
        raise UsageError(str(err)) from None
