"""Methods: each a frozen dataclass implementing the hooks of ``ebmbd.methods.base.Method``."""

from ebmbd.methods.base import Method
from ebmbd.methods.cem import CEM
from ebmbd.methods.mbd import EBMBD, MBD
from ebmbd.methods.mppi import MPPI
from ebmbd.methods.projection import DPCCMBD, ProjectedMBD

REGISTRY: dict[str, type[Method]] = {
    "mbd": MBD,
    "eb-mbd": EBMBD,
    "projected-mbd": ProjectedMBD,
    "dpcc-mbd": DPCCMBD,
    "mppi": MPPI,
    "cem": CEM,
}


def get_method(name: str, **kwargs) -> Method:
    """Build a registered method by name, e.g. ``get_method("eb-mbd", num_samples=100)``."""
    try:
        cls = REGISTRY[name]
    except KeyError:
        raise ValueError(f"unknown method {name!r}; choose one of: {', '.join(sorted(REGISTRY))}") from None
    return cls(**kwargs)


__all__ = ["Method", "MBD", "EBMBD", "ProjectedMBD", "DPCCMBD", "MPPI", "CEM", "REGISTRY", "get_method"]
