"""What a claim is (:class:`Claim`, :class:`Verdict`), the settings every check reads
(:class:`ClaimSettings`), the architecture families the paper names, a check as data
(:func:`claim`: where the paper makes it, what it says, which trials it needs, and its
judgement) and the helpers the judgements share: stable models, LQR's figures, counts."""

from __future__ import annotations

import functools
from collections.abc import Callable, Sequence
from dataclasses import asdict, dataclass, field
from enum import StrEnum
from typing import Any, ClassVar

import pandas as pd

from src.analysis.aggregate import REFERENCE_ARCH
from src.settings import check_fields, require

ERROR = "u_relative_mean_l2"
PLAIN_NETWORKS = ("v_nn", "u_nn")
EQUILIBRIUM_NETWORKS = ("lambda_qrnet", "u_qrnet")
VALUE_MODELS = ("v_nn", "qrnet", "sqrnet")
OUTPUT_MODELS = ("lambda_nn", "lambda_qrnet", "u_nn", "u_qrnet")
JAC_NETWORKS = ("lambda_jac_qrnet", "u_jac_qrnet")
PAPER_ARCHS = (*VALUE_MODELS, *OUTPUT_MODELS)


class Verdict(StrEnum):
    HOLDS = "holds"
    FAILS = "does not hold"
    UNDECIDED = "not enough trials"


@dataclass(frozen=True)
class ClaimSettings:
    """The thresholds of the checks (see the module docstring); ``claims`` of
    ``conf/analysis.yaml``."""

    config_path: ClassVar[str] = "claims"

    min_trials: int = 10
    zero_factor: float = 10.0
    well_above: float = 10.0
    qrnet_paper_failures: float = 2.0
    qrnet_failure_tolerance: float = 1.0
    alpha: float = 0.05
    eigenvalue_tol: float = 1e-6

    def __post_init__(self) -> None:
        check_fields(self)
        require(self.min_trials >= 1, self, "min_trials", "must be at least 1")
        for name in ("zero_factor", "well_above", "eigenvalue_tol"):
            require(getattr(self, name) > 0, self, name, "must be positive")
        for name in ("qrnet_paper_failures", "qrnet_failure_tolerance"):
            require(0 <= getattr(self, name) <= 50, self, name, "must lie in [0, 50]")
        require(0 < self.alpha < 1, self, "alpha", "must lie in (0, 1)")


@dataclass(frozen=True)
class Claim:
    """One claim: where the paper makes it, what it says, the verdict and its figures."""

    name: str
    section: str
    statement: str
    verdict: Verdict
    figures: dict[str, Any] = field(default_factory=dict)
    paper: str = ""
    ours: str = ""

    def to_dict(self) -> dict[str, Any]:
        return {**asdict(self), "verdict": self.verdict.value}


def complete_sizes(table: pd.DataFrame, archs: Sequence[str], min_trials: int) -> list[int]:
    """The sizes at which every one of ``archs`` has at least ``min_trials`` trials."""
    sizes = []
    for ntraj in sorted(table["ntraj"].unique()) if len(table) else []:
        at = table[table["ntraj"] == ntraj]
        if all((at["arch"] == a).sum() >= min_trials for a in archs):
            sizes.append(int(ntraj))
    return sizes


def trials_of(table: pd.DataFrame, archs: Sequence[str], sizes: Sequence[int]) -> pd.DataFrame:
    return table[table["arch"].isin(archs) & table["ntraj"].isin(sizes)]


def is_stable(rows: pd.DataFrame) -> pd.Series:
    return (rows["locally_stable"] == 1.0) & (rows["mc_stable"] == 1.0)


def lqr_figure(table: pd.DataFrame, column: str) -> float | None:
    rows = table[table["arch"] == REFERENCE_ARCH][column].dropna()
    return float(rows.iloc[0]) if len(rows) else None


@dataclass(frozen=True)
class Judgement:
    """What a judgement found: whether the claim holds, the figures behind it, and the paper's
    own figure beside ours where the paper gives one."""

    holds: bool
    figures: dict[str, Any]
    paper: str = ""
    ours: str = ""


@dataclass(frozen=True)
class Undecided:
    """A judgement that cannot be made from the table, and why."""

    why: str


#: A claim's judgement over the table and its complete sizes.
Judge = Callable[[pd.DataFrame, list[int], "ClaimSettings"], Judgement | Undecided]
#: A claim check: the table and the thresholds in, the claim out.
Check = Callable[[pd.DataFrame, "ClaimSettings"], Claim]


def claim(
    section: str, statement: str, archs: Sequence[str], missing: str, min_sizes: int = 1
) -> Callable[[Judge], Check]:
    """The check of the claim a judgement judges, named after it: made in the paper's
    ``section``, saying ``statement`` (a template of the settings, ``{s.alpha:g}``), about
    ``archs``. Undecided (``missing``) unless at least ``min_sizes`` sizes are complete (every
    one of ``archs`` has ``min_trials`` trials there); the judgement sees those sizes."""

    def check_of(judge: Judge) -> Check:
        @functools.wraps(judge)
        def check(table: pd.DataFrame, s: ClaimSettings) -> Claim:
            name, text = judge.__name__, statement.format(s=s)
            sizes = complete_sizes(table, archs, s.min_trials)
            found = Undecided(missing) if len(sizes) < min_sizes else judge(table, sizes, s)
            if isinstance(found, Undecided):
                return Claim(name, section, text, Verdict.UNDECIDED, {"missing": found.why})
            verdict = Verdict.HOLDS if found.holds else Verdict.FAILS
            return Claim(name, section, text, verdict, found.figures, found.paper, found.ours)

        return check

    return check_of


def stable_counts(rows: pd.DataFrame, column: str) -> tuple[int, int]:
    """(stable, total) of ``rows`` by ``column``."""
    return int((rows[column] == 1.0).sum()), len(rows)


def fractions_text(fractions: Sequence[float], names: Sequence[str]) -> str:
    return ", ".join(
        f"{n} {f:.0%} Monte Carlo stable" for n, f in zip(names, fractions, strict=True)
    )
