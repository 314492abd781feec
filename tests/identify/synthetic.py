"""The identifier's synthetic recordings: `rig.synthetic` under the names these tests use.

`make_record` is `rig.synthetic.hidden_effect_record` (the plant's own integrator at a
quarter of the fitter's step, the encoder's offset, white noise, quantisation).
"""

from __future__ import annotations

from rig import plant
from rig.records import Record
from rig.synthetic import hidden_effect_record, noise_floor

__all__ = ["PAPER_COULOMB", "make_record", "noise_floor"]

PAPER_COULOMB = dict(viscous_per_s=0.06151, coulomb_rad_s2=0.04273)


def make_record(params: plant.PlantParameters, *, theta0: float = 1.0, omega0: float = 0.0, **options) -> Record:
    """A recording of ``params`` released from (theta0, omega0); see hidden_effect_record."""
    return hidden_effect_record(params, theta0_rad=theta0, omega0_rad_s=omega0, **options)
