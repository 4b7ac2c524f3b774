"""Control: signed powers and sliding surfaces (SPEC §3), the hierarchical composition
(§4), the ELM estimator (§5), LQR, and the registry of controllers by name (§6)."""

from ipcjax.control.base import ControlInfo, Controller, Model
from ipcjax.control.gains import (
    ElmHnftsmGains,
    ElmHntsmGains,
    HnftsmGains,
    HntsmGains,
    HsmcGains,
    LqrGains,
)
from ipcjax.control.registry import (
    CONTROLLERS,
    ControllerSpec,
    Option,
    entry,
    make,
    register,
    registered,
    unregister,
)

__all__ = [
    "CONTROLLERS",
    "ControlInfo",
    "Controller",
    "ControllerSpec",
    "ElmHnftsmGains",
    "ElmHntsmGains",
    "HnftsmGains",
    "HntsmGains",
    "HsmcGains",
    "LqrGains",
    "Model",
    "Option",
    "entry",
    "make",
    "register",
    "registered",
    "unregister",
]
