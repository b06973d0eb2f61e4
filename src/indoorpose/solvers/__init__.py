"""Pure numerical estimators (no I/O)."""

from indoorpose.solvers.ranging import (
    RangingFix,
    classical_mds,
    mds_locate,
    procrustes,
    range_weights,
    smacof,
    srls,
    srls_cost,
)
from indoorpose.solvers.resection import Resection, ResectionConfig, resect
from indoorpose.solvers.rigid import RigidFit, affine_extrinsic_ls, kabsch, rigid_ls
from indoorpose.solvers.robust import mad, tukey_psi, tukey_rho, tukey_weight

__all__ = [
    "Resection", "ResectionConfig", "resect", "mad", "tukey_psi", "tukey_rho", "tukey_weight",
    "RangingFix", "srls", "srls_cost", "classical_mds", "smacof", "mds_locate", "procrustes", "range_weights",
    "RigidFit", "rigid_ls", "kabsch", "affine_extrinsic_ls",
]
