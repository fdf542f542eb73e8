"""Run an untwine command with a variant of the harness cell: same names, same seeds.

A variant changes a catalog harness's fields (``--set harness_74.connectors=...``) or the
harness bins' inner size (``--bin``) while every name stays what it was, so that
``untwine bench --task actions`` draws the same piles (the same seeds and harness counts)
as the default cell and the two runs compare pile for pile. The command runs in a child
process with a ``sitecustomize`` that applies the variant at start-up, in the bench's worker
processes too (they are spawned, and inherit the environment).

    python benchmarks/harness_variant.py --set \\
        'harness_74.connectors=[[0.010,0.022,0.013],[0.008,0.018,0.011],[0.007,0.014,0.009]]' \\
        -- bench --task actions --shapes harness_74 --piles 20 --seed 0 --workers 2 \\
           --actions a_dl --out DATA/tconn

The variant is written beside the run as ``variant.json`` when the command has ``--out``.
Pile files record a fingerprint of the model, so a variant's piles are refused by a cell
without the variant (and the other way round).
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
from pathlib import Path

_SITE = """
import json, os
import harness_variant
harness_variant.apply(json.loads(os.environ["UNTWINE_VARIANT"]))
"""


def apply(variant: dict) -> None:
    """Put ``variant`` into this process's cell: the bins' size, the catalog's fields."""
    if variant.get("bin"):
        import untwine.sim.world as world

        world.HARNESS_BIN = tuple(float(x) for x in variant["bin"])
    import untwine.sim.harness as harness

    for name, fields in variant.get("harness", {}).items():
        harness._CATALOG[name].update(fields)
        harness._CACHE.pop(name, None)


def parse(argv: list[str]) -> tuple[dict, list[str]]:
    if "--" not in argv:
        raise SystemExit("harness_variant: give the untwine command after --")
    k = argv.index("--")
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--bin", default=None, help="inner size of the harness bins: X,Y,Z (m)")
    ap.add_argument(
        "--set",
        action="append",
        default=[],
        metavar="HARNESS.FIELD=JSON",
        help="a catalog harness's field, its value in JSON (repeatable)",
    )
    a = ap.parse_args(argv[:k])
    from untwine.sim.harness import _CATALOG, HarnessSpec

    variant: dict = {"harness": {}}
    if a.bin:
        try:
            size = [float(v) for v in a.bin.split(",")]
        except ValueError:
            raise SystemExit(f"harness_variant: --bin {a.bin!r} is not X,Y,Z") from None
        if len(size) != 3 or not all(0.1 <= v <= 2.0 for v in size):
            raise SystemExit("harness_variant: --bin needs three sizes in 0.1..2 m")
        variant["bin"] = size
    for item in a.set:
        key, sep, value = item.partition("=")
        name, dot, fld = key.partition(".")
        if not sep or not dot:
            raise SystemExit(f"harness_variant: --set {item!r} is not HARNESS.FIELD=JSON")
        if name not in _CATALOG:
            raise SystemExit(f"harness_variant: unknown harness {name!r}")
        if fld not in HarnessSpec.__dataclass_fields__ or fld in ("name", "tags"):
            raise SystemExit(f"harness_variant: {fld!r} is not a harness field")
        try:
            val = json.loads(value)
        except json.JSONDecodeError:
            raise SystemExit(f"harness_variant: the value of {key} is not JSON") from None
        variant["harness"].setdefault(name, {})[fld] = val
    from untwine.errors import UntwineError
    from untwine.sim.harness import get_harness

    apply(variant)  # here first: a bad variant fails before the command runs
    for name in variant["harness"]:
        try:
            get_harness(name)
        except (UntwineError, TypeError, ValueError) as exc:
            raise SystemExit(f"harness_variant: {exc}") from None
    return variant, argv[k + 1 :]


def main(argv: list[str] | None = None) -> int:
    variant, command = parse(sys.argv[1:] if argv is None else argv)
    if "--out" in command:
        out = Path(command[command.index("--out") + 1])
        out.mkdir(parents=True, exist_ok=True)
        (out / "variant.json").write_text(json.dumps(variant, indent=1) + "\n")
    print("variant:", json.dumps(variant), flush=True)
    with tempfile.TemporaryDirectory() as site:
        Path(site, "sitecustomize.py").write_text(_SITE)
        env = dict(os.environ, UNTWINE_VARIANT=json.dumps(variant))
        here = str(Path(__file__).resolve().parent)  # for the sitecustomize's import
        env["PYTHONPATH"] = os.pathsep.join(p for p in (site, here, env.get("PYTHONPATH")) if p)
        cmd = [sys.executable, "-c", "import sys; from untwine.cli import main; sys.exit(main())"]
        return subprocess.call([*cmd, *command], env=env)


if __name__ == "__main__":
    sys.exit(main())
