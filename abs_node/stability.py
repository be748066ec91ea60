"""The closed loop's stability and gain formulas of the paper (Eqs. 12, 13, 15), pure
arithmetic: the one copy the config check, the gain design and the tests use."""

from __future__ import annotations


def eq13b_bound(beta: float) -> float:
    """Upper stability bound on kv*dt for a given beta (Eq. 13b): 2 (2 - beta) / beta."""
    return 2.0 * (2.0 - beta) / beta


def eq15_kv_dt(beta: float) -> float:
    """The gain minimising the worst regulation error (Eq. 15): (2 - beta) / beta."""
    return (2.0 - beta) / beta


def check_kv_dt(kv_dt: float, beta_hi: float, period_ms: float) -> None:
    """``ValueError`` unless 0 < kv*dt < Eq. 13b's bound at the top of the beta range
    (where the bound is tightest)."""
    bound = eq13b_bound(beta_hi)
    if not 0 < kv_dt < bound:
        raise ValueError(
            f"controller: kv*dt = {kv_dt:.4g} is outside the stability bound of Eq. 13b for "
            f"beta up to {beta_hi:g}: 0 < kv*dt < {bound:.4g} (kv = {kv_dt / (period_ms / 1000.0):.4g} 1/s at dt = {period_ms:g} ms)"
        )
