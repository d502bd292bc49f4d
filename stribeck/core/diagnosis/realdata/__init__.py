"""Diagnosis on measured drives, one module per data set: the EMPS benchmark (Janot, Gautier,
Brunot 2019; :mod:`.emps`, its data and model in :mod:`.emps_model`), the HSM150 torque-step
runs (:mod:`.hsm150`) and one rack-and-pinion stroke (:mod:`.rack_pinion`); what they share
(reading a checked table, the named remainder) is in :mod:`.table`. Pure functions; the data
layout is described in ``shared/data/real/*/README.md``.
"""

from __future__ import annotations

from stribeck.core.diagnosis.realdata.emps import REFERENCE_FIGURES, diagnose_emps, fit_emps_effects, fit_emps_remainder
from stribeck.core.diagnosis.realdata.emps_model import (
    EMPS_COLUMNS,
    emps_regressors,
    fit_emps_reference,
    force_error,
    load_emps,
)
from stribeck.core.diagnosis.realdata.hsm150 import diagnose_hsm150
from stribeck.core.diagnosis.realdata.rack_pinion import diagnose_rack_pinion
from stribeck.core.diagnosis.realdata.table import named_remainder, read_table

__all__ = [
    "EMPS_COLUMNS",
    "REFERENCE_FIGURES",
    "diagnose_emps",
    "diagnose_hsm150",
    "diagnose_rack_pinion",
    "emps_regressors",
    "fit_emps_effects",
    "fit_emps_reference",
    "fit_emps_remainder",
    "force_error",
    "load_emps",
    "named_remainder",
    "read_table",
]
