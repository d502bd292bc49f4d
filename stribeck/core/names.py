"""Well-known names of ``shared/RIG.md``, in one place: signals with units, modes, references."""

SIGNAL_UNITS: dict[str, str] = {
    "t": "s",
    "u": "A",
    "omega": "rps",
    "omega_ref": "rps",
    "theta": "rev",
    "theta_ref": "rev",
    "x": "m",
    "i": "A",
    "friction_hat": "A",
    "error": "rps",
    "friction": "A",  # the simulated rig's true friction, for checks (not a sensor)
    "theta_motor": "rev",  # the simulated motor's true angle and velocity (the sensors may differ)
    "omega_motor": "rps",
}

CAPTURE_SIGNALS = ("u", "omega", "omega_ref", "theta", "theta_ref", "x", "i", "friction_hat", "error")
"""what a TRACE capture can record (the loop's signals; ``friction`` is the simulation's own)"""
CONTROLLERS = ("open_loop", "pi", "pid", "nfl", "nfl_adaptive", "lugre", "nfl_informed")
"""what a user chooses; ``nfl_informed`` is the NFL (its gains) with a compensation from a diagnosis"""
MODES = ("idle", "identify", "train", "track")
PROTOCOLS = ("gap-probe", "gap-probe-slow", "tracking", "identify")
"""the standard recordings: RIG.md's three and the project's ``gap-probe-slow``
(:mod:`stribeck.core.experiments.protocols`)"""
REFERENCES = ("paper", "sine", "constant", "step")
EXPORT_FORMATS = ("csv", "mf4", "mat")
"""what a recording exports to: the interchange CSV, ASAM MDF 4, MATLAB level-5 .mat"""
GAP_CASE_KINDS = ("null", "single", "pair", "outside", "many", "mixed", "scenario")
"""the gap benchmark's case kinds (:mod:`stribeck.core.diagnosis.benchmark`)"""
GAIN_SET_NAMES = {"sim": "paper-sim", "exp": "paper-exp"}
