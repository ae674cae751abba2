"""A custom experiment from scratch: geometry, fluid, particle, gradient source, bolus.

    python experiments/custom_experiment.py

A Y junction (branches at ±45°, as wide as the 1 mm parent), a 60 %
glycerol–water carrier at 25 °C flowing at 1 cm/s, 50 µm magnetite beads, a static 45 mT/m
gradient (a coil held on, no duty cycle) toward the lower branch, and a bolus of 100 beads: the fraction reaching each
outlet against the flow split, with and without the gradient (docs/environments.md). (A T
junction, ``t_junction(0.5e-3, "branch", ...)``, traps about half of a neutral bolus in the
v1 motion; docs/environments.md, "Bolus outlet fractions".)
"""

import math

from mrinav.envs.bolus import run_bolus
from mrinav.envs.published import magnetite_bead
from mrinav.envs.scenarios import build_scenario
from mrinav.fluids import fluid
from mrinav.nav.junctions import y_junction
from mrinav.nav.sources import StaticGradient

tree = y_junction(0.5e-3, math.radians(45), daughters="equal", parent_length=15e-3)  # geometry [m]
carrier = fluid({"name": "glycerol_water", "mass_fraction": 0.6, "temperature": "25 degC"})
bead = magnetite_bead(50e-6)                                                           # particle
source = StaticGradient(max_gradient="45 mT/m", axial_field="1.5 T", command_period="30 ms")   # a held coil
scn = build_scenario(tree, 0.01, body=bead, source=source, fluid=carrier, physics="v1", start_axial=0.5e-3,
                     name="custom_y")

print(f"carrier {carrier.name}: {carrier.viscosity * 1e3:.2f} mPa s, {carrier.density:.0f} kg/m3")
side = int(tree.leaves[1])                          # the branch at −45°, toward −y
for label, g in (("no gradient", None), ("45 mT/m toward the lower branch", [0.0, -source.max_gradient])):
    res = run_bolus(scn, 100, gradient=g, seed=0)   # bolus
    for leaf, cell in res.fractions["per_outlet"].items():
        lo, hi = cell["ci"]
        print(f"{label:31s} leaf {leaf}{' (lower)' if leaf == side else '        '}: {cell['fraction']:.2f} "
              f"[{lo:.2f}, {hi:.2f}]  flow split {res.flow_split[leaf]:.2f}")
    print(f"{label:31s} still in the tree after {scn.max_episode_steps} cycles: "
          f"{res.fractions['unresolved']['count']}")
