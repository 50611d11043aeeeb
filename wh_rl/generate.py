"""``python -m wh_rl.generate``: write seeded warehouse maps (``wh_rl.warehouse.generator``) as layout files.

    python -m wh_rl.generate --seed 7 --out maps/            # maps/generated-7.yaml
    python -m wh_rl.generate --seed 100 --count 20 --out heldout/ --show
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from wh_rl.common.cli import at_least_one
from wh_rl.common.errors import UserError
from wh_rl.config import GeneratorConfig
from wh_rl.warehouse.generator import generate_layout, write_layout


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m wh_rl.generate", description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--seed", type=int, default=0, help="first seed")
    parser.add_argument("--count", type=at_least_one, default=1, help="maps to write, seeds seed .. seed+count-1")
    parser.add_argument("--out", type=Path, default=Path("."), help="folder for generated-<seed>.yaml files")
    parser.add_argument("--show", action="store_true", help="print each map")
    args = parser.parse_args(argv)
    try:
        for seed in range(args.seed, args.seed + args.count):
            layout = generate_layout(GeneratorConfig(seed=seed))
            path = write_layout(layout, args.out / f"{layout.name}.yaml")
            print(f"{path}: {layout!r}")
            if args.show:
                print(layout.ascii_map)
    except (UserError, OSError) as err:
        print(f"wh_rl.generate: error: {err}", file=sys.stderr)
        return 2
    return 0


if __name__ == "__main__":
    sys.exit(main())
