"""The published experiments of mrinav.envs.published: the model's predictions over every
unknown parameter's range, next to what each paper reports.

    python experiments/published_experiments.py [--n 200] [--out experiments/published_experiments.json]

Mathieu & Martel 2007: a bolus of ``--n`` particles per set-up (mrinav.envs.bolus.run_bolus,
v1 and v0 motion), the fraction at the targeted outlet with its Wilson interval, over the
upstream length, branch angle, M_s and carrier. Folio & Ferreira 2017: the floor speed of
the steel bead (mrinav.nav.bead_wall) over carrier, friction, duty cycle and M_s.
"""

from __future__ import annotations

import argparse
import itertools
import math
import time

from mrinav.envs.bolus import run_bolus
from mrinav.envs.published import PUBLISHED, folio_ferreira_2017, mathieu_martel_2007
from mrinav.io import atomic_write_json


def mathieu(n: int) -> list[dict]:
    rows = []
    fluids = {"water 20 degC": "water", "water 37 degC": {"name": "water", "temperature": "37 degC"}}
    for physics, L, ang, ms, (fname, fl) in itertools.product(
            ("v1", "v0"), (2e-3, 5e-3, 10e-3, 20e-3), (math.radians(30), math.radians(60)), (3.0e5, 4.8e5),
            fluids.items()):
        scn = mathieu_martel_2007(upstream_length=L, branch_angle=ang, saturation_magnetization=ms, fluid=fl,
                                  physics=physics)
        t0 = time.perf_counter()
        res = run_bolus(scn, n, gradient=[0.0, scn.scanner.max_gradient], seed=0)
        target = res.fractions["per_outlet"][1]
        zero = run_bolus(scn, n, gradient=None, seed=0).fractions["per_outlet"][1]
        rows.append({"physics": physics, "upstream_length_m": L, "branch_angle_deg": math.degrees(ang),
                     "saturation_magnetization_A_m": ms, "fluid": fname, "n": n,
                     "target_fraction": target["fraction"], "target_ci": target["ci"],
                     "target_fraction_no_gradient": zero["fraction"], "no_gradient_ci": zero["ci"],
                     "unresolved": res.fractions["unresolved"]["count"], "wall_s": time.perf_counter() - t0})
        print(f"mathieu {physics} L={L * 1e3:g} mm angle={math.degrees(ang):.0f} Ms={ms:.2g} {fname}: "
              f"{target['fraction']:.3f} {[round(x, 3) for x in target['ci']]} (no gradient {zero['fraction']:.3f})")
    return rows


def folio() -> list[dict]:
    rows = []
    fluids = {"water": "water", "glycerol-water 0.6": {"name": "glycerol_water", "mass_fraction": 0.6},
              "glycerol-water 0.85": {"name": "glycerol_water", "mass_fraction": 0.85}}
    for (fname, fl), mu, duty, ms in itertools.product(fluids.items(), (0.1, 0.3, 0.5), (0.3, 0.5, 0.8),
                                                       (1.2e6, 1.6e6)):
        out = folio_ferreira_2017(fluid=fl, friction=mu, duty=duty, saturation_magnetization=ms)
        rows.append({"fluid": fname, "friction": mu, "duty": duty, "saturation_magnetization_A_m": ms, **out})
        print(f"folio {fname} mu={mu} duty={duty} Ms={ms:.2g}: {out['speed_m_s'] * 1e3:.3g} mm/s {out['mode']} "
              f"Re={out['max_reynolds']:.3g}")
    return rows


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--n", type=int, default=200, help="bodies per bolus")
    ap.add_argument("--out", default="experiments/published_experiments.json")
    args = ap.parse_args()
    data = {}
    for key, rows in (("mathieu_martel_2007", mathieu(args.n)), ("folio_ferreira_2017", folio())):
        p = PUBLISHED[key]
        data[key] = {"source": p.source, "setup": p.setup, "reported": p.reported,
                     "unknowns": {k: list(v) for k, v in p.unknowns.items()}, "rows": rows}
    atomic_write_json(args.out, data)
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
