"""Tire and traction models: slip definitions, traction curves ``mu(slip)`` (eq. (23) of
Balakrishna & Ghosal, Burckhardt, Dugoff, the Magic Formula) and Pacejka ``.tir`` files
with their Magic Formula 5.2. The bottom layer: imports nothing of jaxslip but its private
helpers."""

from . import slip, tir, traction

__all__ = ["slip", "tir", "traction"]
