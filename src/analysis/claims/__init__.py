"""The paper's claims, checked against a results table (`sec: numerical results`, `sec: QRnet`).

Each check is a function of the table (one row per trial, the columns of
:func:`src.tracking.results_table`) that returns a :class:`Claim`: the statement, the figures
behind it and a :class:`Verdict`. A check only uses *complete* sizes: a training-set size at
which every architecture the claim is about has at least ``min_trials`` trials (the protocol's
ten); with no complete size (two for a trend over sizes) the verdict is "not enough trials".

Definitions and thresholds (:class:`ClaimSettings`), stated here rather than hidden:

- *stable*: ``locally_stable == 1`` (the closed-loop Jacobian at the equilibrium found is
  Hurwitz) and ``mc_stable == 1`` (every Monte Carlo trajectory reaches a steady state).
- "steady states zero up to integration tolerance": every worst final norm of a stable model
  at most ``zero_factor`` × LQR's (LQR has ``x_f`` as its exact equilibrium, so its final
  norm is what the steady-state rule alone leaves).
- "QRnet's steady states are non-zero (well above)": the median worst final norm of the stable
  QRnet models at least ``well_above`` × the median of the stable λ-/u-QRnet models'.
- "all but about 2 of 50": the number of QRnet models failing the Monte Carlo test, scaled to
  50 models, within ``qrnet_failure_tolerance`` of the paper's ``qrnet_paper_failures`` (2):
  none failing is not what the paper saw, and neither is ten.
- "as likely" / "no more reliable": Fisher's exact test on the counts of stable models finds no
  difference at level ``alpha`` (two-sided for "as likely", one-sided for "no more");
  "significantly worse": the one-sided test finds a difference below ``alpha``.
- "falls with test error": Spearman's rank correlation of test error and extra cost over the
  stable models is positive with p-value below ``alpha``; "more data gives a better model":
  every architecture's test error falls with the training-set size (Spearman, negative, p
  below ``alpha``).
- "train faster": at every size, the value models' training CPU times are greater than the
  λ/u models' (one-sided Mann-Whitney U test below ``alpha``); CPU time, not wall time, so
  that other work on the machine does not decide it (wall time where a record has none).
- "without sacrificing optimality": where plain networks have stable models, the stable
  QRnet, λ-QRnet and u-QRnet models' mean extra cost is not greater than theirs (one-sided
  Mann-Whitney, no difference at ``alpha``).

Each claim carries the paper's own figure where the paper gives one (:attr:`Claim.paper`),
and the report puts it beside ours.
"""

from __future__ import annotations

from collections.abc import Callable

import pandas as pd

from src.analysis.claims.base import (
    PLAIN_NETWORKS,
    Claim,
    ClaimSettings,
    Verdict,
    complete_sizes,
)
from src.analysis.claims.performance import (
    extra_cost_falls_with_error,
    more_data_better_model,
    output_models_train_faster,
    stability_without_sacrificing_optimality,
    stable_networks_beat_lqr,
)
from src.analysis.claims.reliability import (
    accurate_plain_networks_fail,
    equilibrium_networks_reach_zero,
    equilibrium_networks_stable,
    jac_networks_match_lqr,
    plain_networks_need_data,
    qrnet_mostly_stable,
    qrnet_nonzero_steady_states,
    sqrnet_no_more_reliable,
    sqrnet_worse_than_qrnet,
    u_nn_as_unstable_as_v_nn,
)
from src.analysis.claims.report import claims_json, claims_markdown, code_note, protocol_notes

#: Every check, in the order of the report.
CHECKS: tuple[Callable[[pd.DataFrame, ClaimSettings], Claim], ...] = (
    equilibrium_networks_stable,
    qrnet_mostly_stable,
    qrnet_nonzero_steady_states,
    equilibrium_networks_reach_zero,
    plain_networks_need_data,
    accurate_plain_networks_fail,
    u_nn_as_unstable_as_v_nn,
    sqrnet_no_more_reliable,
    sqrnet_worse_than_qrnet,
    stable_networks_beat_lqr,
    extra_cost_falls_with_error,
    more_data_better_model,
    stability_without_sacrificing_optimality,
    output_models_train_faster,
    jac_networks_match_lqr,
)


def check_claims(table: pd.DataFrame, settings: ClaimSettings | None = None) -> list[Claim]:
    """Every claim of :data:`CHECKS` on ``table``."""
    settings = settings or ClaimSettings()
    return [check(table, settings) for check in CHECKS]


__all__ = [
    "CHECKS",
    "PLAIN_NETWORKS",
    "Claim",
    "ClaimSettings",
    "Verdict",
    "check_claims",
    "claims_json",
    "claims_markdown",
    "code_note",
    "complete_sizes",
    "protocol_notes",
]
