"""The claims report: ``claims.md`` (a table beside the paper's figures, with what the
protocol did differently and which code the trials come from) and ``claims.json``."""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any

import pandas as pd

from src.analysis.aggregate import REFERENCE_ARCH
from src.analysis.claims.base import (
    Claim,
)
from src.files import strict_json


def _figure_text(value: Any) -> str:
    if isinstance(value, float):
        return "nan" if math.isnan(value) else f"{value:.4g}"
    if isinstance(value, dict):
        return ", ".join(f"{k}: {_figure_text(v)}" for k, v in value.items())
    if isinstance(value, list | tuple):
        return "[" + ", ".join(_figure_text(v) for v in value) + "]"
    return str(value)


def claims_markdown(
    claims: Sequence[Claim], notes: Sequence[str] = (), source: str | None = None
) -> str:
    """The report: where its trials come from (``source``: :func:`code_note`), a table of
    verdicts, then each claim with its figures; ``notes`` (where the protocol departs from
    the paper's) after the table."""
    lines = ["# The paper's claims, checked", ""]
    if source:
        lines += [f"Trials: {source}.", ""]
    lines += ["| claim | where | the paper | ours | verdict |", "|---|---|---|---|---|"]
    lines += [
        f"| {c.name} | {c.section} | {c.paper} | {c.ours} | **{c.verdict.value}** |" for c in claims
    ]
    if notes:
        lines += ["", "## Where this protocol departs from the paper's", ""]
        lines += [f"- {n}" for n in notes]
    lines += ["", "## The claims and their figures", ""]
    for c in claims:
        lines += [f"### {c.name}: {c.verdict.value}", "", f"{c.statement} ({c.section}).", ""]
        lines += [f"- {k}: {_figure_text(v)}" for k, v in c.figures.items()]
        lines.append("")
    return "\n".join(lines)


def claims_json(claims: Sequence[Claim]) -> str:
    """The claims as JSON (NaN written as ``null``)."""
    return strict_json([c.to_dict() for c in claims])


#: The authors' L-BFGS ``maxiter``: a safety cap, below which a cap is a departure.
SAFETY_CAP = 30_000
#: The paper's test set (`sec: burgers description`): 400 Burgers trajectories.
PAPER_TEST_POINTS = 66_060


def protocol_notes(table: pd.DataFrame) -> list[str]:
    """Where the protocol of ``table``'s trials departs from the paper's, from the table."""
    trained = table[table["arch"] != REFERENCE_ARCH]
    notes = []
    if "dtype" in trained and trained["dtype"].notna().any():
        dtypes = ", ".join(sorted(set(trained["dtype"].dropna())))
        notes.append(
            f"training precision: {dtypes} (every model is evaluated in float64; the "
            "authors' implementation trains in float32)"
        )
    if "max_iter" in trained and trained["max_iter"].notna().any():
        cap = int(trained["max_iter"].max())
        at_cap = int((trained["train_iterations"] >= trained["max_iter"]).sum())
        if cap < SAFETY_CAP:
            notes.append(
                f"L-BFGS stops after at most {cap} iterations ({at_cap} of {len(trained)} "
                "models stopped there); the paper's stops on the relative change of the loss, "
                "so the training times (output_models_train_faster) are those of capped runs, "
                "and a plain network that fails under the cap may pass when trained on to the "
                "loss rule (plain_networks_need_data, accurate_plain_networks_fail)"
            )
        else:
            notes.append(
                "L-BFGS stops on the relative change of the loss, as the paper's does: "
                f"{at_cap} of {len(trained)} models reached the safety cap of {cap} iterations"
            )
    burgers = "problem" in table and set(table["problem"]) == {"burgers"}
    if burgers and "n_test_points" in table and table["n_test_points"].notna().any():
        points = ", ".join(f"{int(p):,}" for p in sorted(set(table["n_test_points"].dropna())))
        notes.append(
            f"the test set's 400 trajectories have {points} points (the paper's: "
            f"{PAPER_TEST_POINTS:,}): the BVP solver's meshes differ"
        )
    return notes


def code_note(table: pd.DataFrame) -> str:
    """Which commits the trials of ``table`` come from, and how many from edited code
    (its ``code`` column: :func:`src.provenance.code_state`)."""
    commits = sorted({c[:12] for c in table["commit"].dropna()})
    shown = ", ".join(commits[:3]) + (f" and {len(commits) - 3} more" if len(commits) > 3 else "")
    states = table["code"].value_counts()
    parts = [
        f"{states[state]} {label}"
        for state, label in (
            ("settings", "with settings edited (their params say how)"),
            ("edited", "from edited code"),
            ("uncommitted", "from no known commit"),
        )
        if state in states
    ]
    source = f"commit{'s' if len(commits) != 1 else ''} {shown}" if commits else "no commit"
    if not parts:
        return f"{len(table)}, all from {source} with a clean tree"
    return f"{len(table)} from {source}, " + ", ".join(parts)
