"""Markdown table of ``benchmarks/results/env.json``; optionally splice it into a file.

    python benchmarks/readme_table.py [--json benchmarks/results/env.json] [--write README.md]

With ``--write FILE`` the text between ``<!-- bench_env:begin -->`` and
``<!-- bench_env:end -->`` in FILE is replaced by the table; missing markers are an error.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

BEGIN = "<!-- bench_env:begin -->"
END = "<!-- bench_env:end -->"


class MarkerError(ValueError):
    """The target file lacks the begin/end markers (or has them out of order)."""


def markdown_table(result: dict) -> str:
    m = result.get("machine", {})
    single = result["baselines"]["numpy_single"]["env_steps_per_s"]
    lines = [
        f"Paper scenario ({result.get('num_auvs')} AUVs, {result.get('num_targets')} targets), "
        f"{result['settings']['steps']} steps per run; JAX {result.get('jax')} on "
        f"{m.get('backend', '?')} ({m.get('cpu_count', '?')} CPUs, {m.get('platform', '?')}). "
        f"NumPy single-env loop: {single:,.0f} env-steps/s.",
        "",
        "| E | JAX random steps/s | JAX Q-net steps/s | NumPy vectorized steps/s "
        "| JAX random / NumPy single | JAX random / NumPy vectorized | compile s (random / Q-net) "
        "| peak RSS MiB |",
        "|---:|---:|---:|---:|---:|---:|---:|---:|",
    ]
    for r in result["rows"]:
        lines.append(
            f"| {r['envs']} | {r['jax_random_steps_per_s']:,.0f} | {r['jax_qnet_steps_per_s']:,.0f}"
            f" | {r['numpy_vectorized_steps_per_s']:,.0f}"
            f" | {r['ratio_jax_random_to_numpy_single']:.1f}"
            f" | {r['ratio_jax_random_to_numpy_vectorized']:.1f}"
            f" | {r['jax_random_compile_s']:.2f} / {r['jax_qnet_compile_s']:.2f}"
            f" | {r['peak_rss_mb']:.0f} |"
        )
    return "\n".join(lines)


def replace_between_markers(text: str, table: str) -> str:
    i = text.find(BEGIN)
    j = text.find(END)
    if i < 0 or j < 0 or j < i:
        raise MarkerError(f"markers {BEGIN!r} ... {END!r} not found (in order) in the file")
    return text[: i + len(BEGIN)] + "\n" + table + "\n" + text[j:]


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--json", default="benchmarks/results/env.json")
    ap.add_argument("--write", default=None, help="file whose marked section is replaced")
    args = ap.parse_args(argv)
    table = markdown_table(json.loads(Path(args.json).read_text()))
    print(table)
    if args.write:
        path = Path(args.write)
        try:
            new = replace_between_markers(path.read_text(), table)
        except MarkerError as e:
            print(f"error: {path}: {e}", file=sys.stderr)
            return 2
        path.write_text(new)
        print(f"updated {path}", file=sys.stderr)
    return 0


if __name__ == "__main__":
    sys.exit(main())
