"""Well-known names of the project's MCAP files (topics, schemas, metadata records)."""

from importlib.metadata import PackageNotFoundError, version

TOPIC_STATE = "/rig/state"
TOPIC_PARAMS = "/params"
TOPIC_EVENTS = "/events"
SCHEMA_STATE = "stribeck.RigState"
SCHEMA_PARAM = "stribeck.ParamChange"
SCHEMA_EVENT = "stribeck.Event"
METADATA_RECORDING = "stribeck.recording"
"""rig parameters, fidelity, effects, controller, gains, network, capture settings, version"""
METADATA_RECOVERY = "stribeck.recovery"
"""present in a file rebuilt from a partial one after a crash"""
ATTACHMENT_PARAMS = "params.json"
PARTIAL_SUFFIX = ".part"
"""a capture is written to NAME.mcap.part and renamed to NAME.mcap once complete"""


def software_version() -> str:
    try:
        return version("stribeck")
    except PackageNotFoundError:
        return "0+unknown"


LIBRARY = f"stribeck {software_version()}"
