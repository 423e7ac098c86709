"""The claims check on synthetic results tables where each claim is known to hold or fail."""

from __future__ import annotations

import json

import numpy as np
import pandas as pd
import pytest

from src.analysis.claims import (
    CHECKS,
    ClaimSettings,
    Verdict,
    check_claims,
    claims_json,
    claims_markdown,
    complete_sizes,
    protocol_notes,
)
from src.settings import SettingsError

#: Three seeds: QRnet's "about 2 of 50" cannot be met by 6 models, so the synthetic tables
#: expect none failing (:func:`test_qrnet_mostly_stable_tells_none_from_two_from_ten` checks
#: the paper's figure on 50).
SETTINGS = ClaimSettings(min_trials=3, qrnet_paper_failures=0.0)
SIZES = (8, 128)
SEEDS = (0, 1, 2)


def _row(arch, ntraj, seed, **values):
    return {
        "name": f"{arch}-n{ntraj}-s{seed}",
        "arch": arch,
        "ntraj": ntraj,
        "seed": seed,
        **values,
    }


def paper_like() -> pd.DataFrame:
    """Every claim holds: the structured networks stable, the plain ones stable only with
    much data (and one accurate V-NN and u-NN failing the Monte Carlo test), sQRnet failing
    like them, costs that fall with the error, value models twice as slow."""
    rows = []
    for ntraj in SIZES:
        rows.append(
            _row(
                "lqr",
                ntraj,
                0,
                locally_stable=1.0,
                mc_stable=1.0,
                worst_final_norm=5e-6,
                max_real_eigenvalue=-0.4,
                mean_percent_extra_cost=8.0,
                u_relative_mean_l2=0.3,
                train_seconds=0.0,
            )
        )
        for seed in SEEDS:
            error = (0.06 if ntraj == 8 else 0.01) + 0.002 * seed
            base = {
                "u_relative_mean_l2": error,
                "mean_percent_extra_cost": 100 * error,
                "max_real_eigenvalue": -0.3,
                "train_seconds": 20.0 if ntraj == 8 else 200.0,
            }
            stable = {**base, "locally_stable": 1.0, "mc_stable": 1.0}
            for arch in ("lambda_qrnet", "u_qrnet"):
                rows.append(_row(arch, ntraj, seed, **stable, worst_final_norm=6e-6))
            for arch in ("lambda_jac_qrnet", "u_jac_qrnet"):
                rows.append(
                    _row(
                        arch,
                        ntraj,
                        seed,
                        **{**stable, "max_real_eigenvalue": -0.4},
                        worst_final_norm=6e-6,
                    )
                )
            slow = 2 * base["train_seconds"]
            rows.append(
                _row(
                    "qrnet", ntraj, seed, **{**stable, "train_seconds": slow}, worst_final_norm=3e-4
                )
            )
            rows.append(
                _row(
                    "sqrnet",
                    ntraj,
                    seed,
                    **{**base, "train_seconds": slow},
                    locally_stable=1.0,
                    mc_stable=0.0,
                    worst_final_norm=0.8,
                )
            )
            rows.append(
                _row(
                    "lambda_nn",
                    ntraj,
                    seed,
                    **base,
                    locally_stable=0.0,
                    mc_stable=0.0,
                    worst_final_norm=0.6,
                )
            )
            for arch in ("v_nn", "u_nn"):
                large = ntraj == 128
                values = {
                    **base,
                    "train_seconds": slow if arch == "v_nn" else base["train_seconds"],
                }
                rows.append(
                    _row(
                        arch,
                        ntraj,
                        seed,
                        **values,
                        locally_stable=float(large and seed < 2),
                        mc_stable=float(large and seed == 0),
                        worst_final_norm=1e-5 if large and seed == 0 else 0.6,
                    )
                )
    table = pd.DataFrame(rows)
    table.loc[table["mc_stable"] != 1.0, "mean_percent_extra_cost"] = np.nan
    return table


def _set(table, where, **values):
    table = table.copy()
    for column, value in values.items():
        table.loc[where(table), column] = value
    return table


def _arch(*names):
    return lambda t: t["arch"].isin(names)


FAILING = {
    "equilibrium_networks_stable": lambda t: _set(
        t, lambda t: (t["arch"] == "u_qrnet") & (t["seed"] == 1), mc_stable=0.0
    ),
    "qrnet_mostly_stable": lambda t: _set(
        t, lambda t: (t["arch"] == "qrnet") & (t["seed"] < 2), mc_stable=0.0
    ),
    "qrnet_nonzero_steady_states": lambda t: _set(t, _arch("qrnet"), worst_final_norm=6e-6),
    "equilibrium_networks_reach_zero": lambda t: _set(
        t, lambda t: (t["arch"] == "lambda_qrnet") & (t["seed"] == 2), worst_final_norm=1e-3
    ),
    "plain_networks_need_data": lambda t: _set(
        t, lambda t: (t["arch"] == "v_nn") & (t["ntraj"] == 128), locally_stable=0.0
    ),
    "accurate_plain_networks_fail": lambda t: _set(t, _arch("v_nn", "u_nn"), mc_stable=1.0),
    "u_nn_as_unstable_as_v_nn": lambda t: _set(
        _set(t, _arch("u_nn"), locally_stable=1.0, mc_stable=1.0),
        _arch("v_nn"),
        locally_stable=0.0,
        mc_stable=0.0,
    ),
    "sqrnet_no_more_reliable": lambda t: _set(t, _arch("sqrnet"), mc_stable=1.0),
    "sqrnet_worse_than_qrnet": lambda t: _set(t, _arch("sqrnet"), mc_stable=1.0),
    "more_data_better_model": lambda t: t.assign(u_relative_mean_l2=0.07 - t["u_relative_mean_l2"]),
    "stability_without_sacrificing_optimality": lambda t: _set(
        t,
        _arch("qrnet", "lambda_qrnet", "u_qrnet"),
        mean_percent_extra_cost=10.0,
    ),
    "stable_networks_beat_lqr": lambda t: _set(t, _arch("lqr"), mean_percent_extra_cost=0.5),
    "extra_cost_falls_with_error": lambda t: t.assign(
        mean_percent_extra_cost=10 - t["mean_percent_extra_cost"]
    ),
    "output_models_train_faster": lambda t: _set(
        t, _arch("v_nn", "qrnet", "sqrnet"), train_seconds=1.0
    ),
    "jac_networks_match_lqr": lambda t: _set(
        t, lambda t: (t["arch"] == "u_jac_qrnet") & (t["seed"] == 0), max_real_eigenvalue=-0.3
    ),
}


def _verdicts(table):
    return {c.name: c.verdict for c in check_claims(table, SETTINGS)}


def test_every_claim_has_a_failing_case():
    assert set(FAILING) == {check.__name__ for check in CHECKS}


def test_every_claim_holds_on_a_paper_like_table():
    assert _verdicts(paper_like()) == {name: Verdict.HOLDS for name in FAILING}


@pytest.mark.parametrize("name", sorted(FAILING))
def test_a_claim_fails_where_its_table_contradicts_it(name):
    verdicts = _verdicts(FAILING[name](paper_like()))
    assert verdicts[name] == Verdict.FAILS


@pytest.mark.parametrize("name", sorted(FAILING))
def test_too_few_trials_decide_nothing(name):
    table = paper_like()
    table = table[(table["seed"] < 2) | (table["arch"] == "lqr")]  # two of three per size
    assert _verdicts(table)[name] == Verdict.UNDECIDED


def test_claims_against_lqr_need_an_lqr_run():
    verdicts = _verdicts(paper_like().query("arch != 'lqr'"))
    for name in (
        "equilibrium_networks_reach_zero",
        "stable_networks_beat_lqr",
        "jac_networks_match_lqr",
    ):
        assert verdicts[name] == Verdict.UNDECIDED


def test_only_complete_sizes_are_used():
    table = paper_like()
    incomplete = table[~((table["ntraj"] == 8) & (table["arch"] == "v_nn") & (table["seed"] == 0))]
    assert complete_sizes(table, ("v_nn", "u_nn"), 3) == [8, 128]
    assert complete_sizes(incomplete, ("v_nn", "u_nn"), 3) == [128]
    assert complete_sizes(incomplete, ("u_nn",), 3) == [8, 128]
    # a trend over sizes needs two complete ones
    assert _verdicts(incomplete)["plain_networks_need_data"] == Verdict.UNDECIDED


def test_the_figures_behind_a_verdict():
    claims = {c.name: c for c in check_claims(paper_like(), SETTINGS)}
    per_size = claims["output_models_train_faster"].figures["per_size"]
    ratio = {size: figures["median_ratio"] for size, figures in per_size.items()}
    assert ratio == {"8": pytest.approx(40 / 20), "128": pytest.approx(400 / 200)}
    # 9 value and 12 λ/u models, every value model slower
    assert per_size["8"]["p_value"] < 1e-3
    steady = claims["qrnet_nonzero_steady_states"].figures
    assert steady["ratio"] == pytest.approx(3e-4 / 6e-6)
    failing = claims["accurate_plain_networks_fail"].figures["failing_monte_carlo"]
    assert failing == ["u_nn-n128-s1", "v_nn-n128-s1"]


def test_the_report_lists_every_claim_and_reads_back_as_json():
    claims = check_claims(paper_like(), SETTINGS)
    text = claims_markdown(claims, notes=["the iteration cap is 2000"])
    for claim in claims:
        assert f"| {claim.name} |" in text
    assert "the iteration cap is 2000" in text
    data = json.loads(claims_json(claims))
    assert [c["verdict"] for c in data] == ["holds"] * len(claims)


def test_settings_are_checked():
    with pytest.raises(SettingsError, match="alpha"):
        ClaimSettings(alpha=1.5)
    with pytest.raises(SettingsError, match="min_trials"):
        ClaimSettings(min_trials=2.5)


def test_claims_over_every_network_wait_for_all_seven_architectures():
    table = paper_like()
    partial = table[table["arch"].isin(["v_nn", "lqr"])]  # a run that has done V-NN only
    verdicts = _verdicts(partial)
    assert verdicts["stable_networks_beat_lqr"] == Verdict.UNDECIDED
    assert verdicts["extra_cost_falls_with_error"] == Verdict.UNDECIDED


def test_the_papers_test_set_is_named_only_for_its_problem():
    table = paper_like().assign(n_test_points=70_491.0)
    burgers = protocol_notes(table.assign(problem="burgers"))
    assert any("the paper's: 66,060" in note for note in burgers)
    satellite = protocol_notes(table.assign(problem="satellite"))
    assert not any("66,060" in note for note in satellite)


def _qrnet_failing(failures: int) -> pd.DataFrame:
    """Ten seeds of QRnet at five sizes, ``failures`` of the 50 failing the Monte Carlo test."""
    rows = [
        _row("qrnet", n, seed, locally_stable=1.0, mc_stable=1.0)
        for n in (8, 16, 32, 64, 128)
        for seed in range(10)
    ]
    table = pd.DataFrame(rows)
    table.loc[table.index[:failures], "mc_stable"] = 0.0
    return table


def test_qrnet_mostly_stable_tells_none_from_two_from_ten():
    """The paper's "all but about 2 of 50", on 50 models with the default thresholds."""
    from src.analysis.claims import qrnet_mostly_stable

    settings = ClaimSettings()
    outcome = {k: qrnet_mostly_stable(_qrnet_failing(k), settings) for k in (0, 1, 2, 3, 10)}
    assert {k: c.verdict for k, c in outcome.items()} == {
        0: Verdict.FAILS,
        1: Verdict.HOLDS,
        2: Verdict.HOLDS,
        3: Verdict.HOLDS,
        10: Verdict.FAILS,
    }
    assert outcome[0].figures["against_the_paper"] == "fewer"
    assert outcome[10].figures["against_the_paper"] == "more"
    assert outcome[2].paper == "about 2 of 50 fail the Monte Carlo test"
    assert outcome[2].ours == "2 of 50 fail"


def test_the_training_time_claim_reads_cpu_time_where_records_have_it():
    """Wall time says the value models are slower; their CPU time says they are not: CPU
    time decides (the machine's other work inflates wall clocks)."""
    table = paper_like()
    assert _verdicts(table)["output_models_train_faster"] == Verdict.HOLDS
    value = table["arch"].isin(["v_nn", "qrnet", "sqrnet"])
    cpu = table.assign(train_cpu_seconds=np.where(value, 1.0, table["train_seconds"]))
    claim = {c.name: c for c in check_claims(cpu, SETTINGS)}["output_models_train_faster"]
    assert claim.verdict == Verdict.FAILS and claim.figures["clock"] == "CPU"
    # a model reused from a stopped trial has no time: CPU time still decides, without it
    reused = cpu.copy()
    reused.loc[reused.index[0], ["train_seconds", "train_cpu_seconds"]] = np.nan
    claim = {c.name: c for c in check_claims(reused, SETTINGS)}["output_models_train_faster"]
    assert claim.verdict == Verdict.FAILS and claim.figures["clock"] == "CPU"


def test_the_report_puts_the_papers_figure_beside_ours():
    report = claims_markdown(check_claims(paper_like(), SETTINGS))
    assert "| claim | where | the paper | ours | verdict |" in report
    assert "significantly worse than QRnet | sQRnet 0% Monte Carlo stable, QRnet 100%" in report


def test_the_report_says_how_training_stopped():
    """Capped runs are a departure from the paper's rule; runs to the rule say how many
    reached the safety cap."""
    table = paper_like().assign(train_iterations=2000.0)
    capped = protocol_notes(table.assign(max_iter=2000.0))
    assert any("stops after at most 2000 iterations" in n for n in capped)
    rule = protocol_notes(table.assign(max_iter=30000.0))
    trained = int((table["arch"] != "lqr").sum())
    assert any(f"0 of {trained} models reached the safety cap of 30000" in n for n in rule)


def test_reused_models_without_training_times_decide_nothing_about_speed():
    """The robustness experiments reuse the protocol's models: their records carry no
    training time, and the speed claim is left undecided, not an error."""
    table = paper_like().drop(columns=["train_seconds"])
    assert _verdicts(table)["output_models_train_faster"] == Verdict.UNDECIDED
