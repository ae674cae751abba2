"""A non-finite state is refused with the guard's message, never passed to the kernels."""

import numpy as np
import pytest

from mrinav.constants import MAGNETITE
from mrinav.dem import Particles, Physics, State, compute_forces
from mrinav.dem.guard import StepRefused


@pytest.mark.parametrize("backend", ["numba", "numpy"])
def test_nan_positions_are_refused(backend):
    a = 1e-7
    pos = np.array([[0.0, 0, 0], [2.1 * a, 0, 0], [0, 2.1 * a, 0]])
    part = Particles.from_material(np.full(3, a), MAGNETITE)
    ph = Physics(dim=3, B0=(0, 0, 3.0), terms=frozenset({"dipole", "contact_normal"}))
    st = State.at_rest(pos)
    compute_forces(st, part, ph, backend=backend)  # finite: fine
    st.positions[1, 0] = np.nan
    with pytest.raises(StepRefused, match=r"1 of 3 particle positions are not finite.*non-finite") as e:
        compute_forces(st, part, ph, backend=backend)
    assert e.value.rule == "non-finite"
