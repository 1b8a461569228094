"""Gain synthesis for a target damping ratio: IMSC (Eqs. 26–29), pole placement, LQR and robust LMIs.

All methods work on the linear design model of docs/model.rst (input ``u = ddq_r``, state
``[q_r, q_f, dq_r, dq_f]``, ``u = -K x``) and share one signature::

    tune(model, method, zeta, q_r0=0.0, options=None) -> DesignResult

Every result reports the *realised* closed loop, recomputed from ``K``.  The method
``"optimize"`` of ``tune --method optimize`` and of gains files is
:func:`fsms_design.design.optimize.optimize`: it optimises ``K`` over the exact prediction of
the rig's sampled loop instead of the design model.  It is imported from its module, not
from here, so that the model-based methods do not depend on the loop prediction (the study
cache keys of design-only cases follow the sources they run).
"""

from __future__ import annotations

from .core import tune
from .options import METHODS, OPTIMIZE, TUNE_METHODS, DesignOptions
from .result import DesignResult, load_gains

__all__ = ["METHODS", "OPTIMIZE", "TUNE_METHODS", "DesignOptions", "DesignResult", "load_gains", "tune"]
