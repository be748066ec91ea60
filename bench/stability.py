"""The stability boundaries of the paper's loop, found on the controller's own code.

Bisection on the paper's linear discrete plant (``abs_node.design.closed_loop``): the beta at which
the loop goes unstable for a small gain (Eq. 13a: 2), and the kv*dt at which it goes
unstable for several beta (Eq. 13b: 2 (2 - beta)/beta). Prints JSON.
"""

from __future__ import annotations

import json

from abs_node.design import bisect, diverges
from abs_node.stability import eq13b_bound


def main() -> None:
    beta_crit = bisect(lambda b: diverges(b, 0.01), 1.5, 2.5)
    rows = []
    for beta in (0.2, 0.5, 1.0, 1.2, 1.6):
        k = bisect(lambda kv: diverges(beta, kv), 0.01, 25.0)
        rows.append({"beta": beta, "kv_dt_found": round(k, 4), "kv_dt_eq13b": round(eq13b_bound(beta), 4),
                     "error": round(abs(k - eq13b_bound(beta)) / eq13b_bound(beta), 5)})
    print(json.dumps({"benchmark": "stability", "beta_crit_at_kv_dt_0.01": round(beta_crit, 4),
                      "beta_crit_eq13": round(4 / 2.01, 4), "kv_boundary": rows}, indent=2))


if __name__ == "__main__":
    main()
