"""Step 4: the candidate effects, each fitted on the fitting part of a recording and scored on
the part the fit never saw, grouped by the channel they read (see :mod:`.base`).

``CANDIDATES`` maps each effect's name to its fit, ``fit(rec, nom, device) -> Fitted | None``
(None where the recording lacks the channel); its order is the order they are tried in.
"""

from __future__ import annotations

from stribeck.core.diagnosis.candidates.base import Channel, Fitted
from stribeck.core.diagnosis.candidates.channel_i import cand_current_lag, cand_time_delay
from stribeck.core.diagnosis.candidates.channel_theta import cand_velocity_sensing
from stribeck.core.diagnosis.candidates.channel_u import (
    cand_cogging,
    cand_direction_asymmetry,
    cand_dynamic_friction,
    cand_payload,
    cand_position_friction,
    cand_thermal_drift,
)
from stribeck.core.diagnosis.candidates.channel_x import cand_backlash, cand_string_compliance

__all__ = ["CANDIDATES", "Channel", "Fitted"]

CANDIDATES = {
    "dynamic_friction": cand_dynamic_friction,
    "position_friction": cand_position_friction,
    "direction_asymmetry": cand_direction_asymmetry,
    "cogging": cand_cogging,
    "string_compliance": cand_string_compliance,
    "backlash": cand_backlash,
    "current_lag": cand_current_lag,
    "velocity_sensing": cand_velocity_sensing,
    "time_delay": cand_time_delay,
    "thermal_drift": cand_thermal_drift,
    "payload": cand_payload,
}
