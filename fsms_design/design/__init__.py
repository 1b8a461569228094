"""Gain synthesis for a target damping ratio: IMSC (Eqs. 26–29), pole placement, LQR and robust LMIs.

All methods work on the linear design model of docs/model.rst (input ``u = ddq_r``, state
``[q_r, q_f, dq_r, dq_f]``, ``u = -K x``) and share one signature::

    tune(model, method, zeta, q_r0=0.0, options=None) -> DesignResult

Every result reports the *realised* closed loop, recomputed from ``K``.
"""

from __future__ import annotations

from .core import tune
from .options import METHODS, DesignOptions
from .result import DesignResult, load_gains

__all__ = ["METHODS", "DesignOptions", "DesignResult", "load_gains", "tune"]
