"""Certified regions of attraction of trained closed loops (issue: certified stability).

:mod:`~src.certification.interval` (outward-rounded interval arithmetic),
:mod:`~src.certification.enclosure` (bounds of ``û``, ``F = f(x, û(x))`` and ``∂F/∂x`` over
boxes) and :mod:`~src.certification.region` (the inner ellipsoid and the branch and bound that prove
``Ẇ < 0`` on a sublevel set of ``W = eᵀPe``).
"""

from src.certification.enclosure import ClosedLoopEnclosure, certifiable
from src.certification.interval import Interval
from src.certification.region import Certificate, certify_region

__all__ = ["Certificate", "ClosedLoopEnclosure", "Interval", "certifiable", "certify_region"]
