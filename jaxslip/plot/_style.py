"""Shared conventions of the figures: every axis names its quantity and unit."""

from __future__ import annotations


def label(quantity: str, unit: str | None) -> str:
    """An axis label ``"quantity (unit)"``; ``"(1)"`` for a dimensionless quantity, the
    bare name where the unit is unknown."""
    return f"{quantity} ({unit})" if unit else quantity
