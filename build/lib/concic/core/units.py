"""Physical constants shared by every layer (SI units; the name carries the unit)."""

GRAVITY_MPS2 = 9.81
