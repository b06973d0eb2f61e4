"""Pure numerical estimators (no I/O)."""

from indoorpose.solvers.resection import Resection, ResectionConfig, resect
from indoorpose.solvers.robust import mad, tukey_psi, tukey_rho, tukey_weight

__all__ = ["Resection", "ResectionConfig", "resect", "mad", "tukey_psi", "tukey_rho", "tukey_weight"]
