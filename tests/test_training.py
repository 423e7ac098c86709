import dataclasses

import numpy as np
import pytest
import torch

from src.control import solve_lqr
from src.models import ARCHITECTURES, Scaling, make_controller
from src.models.value import InputGradient
from src.training import (
    TrainSettings,
    check_device,
    loss_and_gradient,
    train,
    training_tensors,
)

NETWORKS = sorted(set(ARCHITECTURES) - {"lqr"})


def _relative_error(model, data):
    """Mean ``‖û - u*‖₂`` over the set divided by the largest ``‖u*‖₂`` (protocol §4.1)."""
    err = np.linalg.norm(model.control(data.x) - data.u, axis=1)
    return err.mean() / np.linalg.norm(data.u, axis=1).max()


def _fit(arch, problem, train_set, seed=0, **params):
    scaling = Scaling.from_data(train_set.x, train_set.lam, train_set.u, train_set.V)
    return make_controller(arch, problem, solve_lqr(problem), scaling, seed=seed, **params)


@pytest.mark.parametrize("arch", NETWORKS)
def test_training_lowers_the_loss_and_beats_the_untrained_network(arch, van_der_pol_data):
    problem, train_set, test_set = van_der_pol_data
    model = _fit(arch, problem, train_set)
    untrained = _relative_error(model, test_set)
    result = train(model, train_set, TrainSettings(max_iter=150))
    assert result.iterations > 0 and result.evaluations >= result.iterations
    assert result.final_loss < 0.5 * result.initial_loss
    assert result.loss_history[-1] == pytest.approx(result.final_loss)
    trained = _relative_error(model, test_set)
    assert trained < untrained
    assert result.seconds > 0 and result.stop_reason


def _loss_of_the_prediction(model, x, u, lam, V):
    """`eq: NN optimization` with the value and λ terms, written from ``predict`` alone."""
    pred = model.predict(x, create_graph=True)
    loss = torch.mean(torch.sum(((pred.u - u) / model.scale_u_half_range) ** 2, dim=1))
    if pred.V is not None:
        loss = loss + model.value_weight * torch.mean((2.0 * (pred.V - V) / model.scale_V_max) ** 2)
    if pred.lam is not None:
        scaled = (pred.lam - lam) / model.scale_lam_half_range
        loss = loss + model.costate_weight * torch.mean(torch.sum(scaled**2, dim=1))
    return loss


@pytest.mark.parametrize("costate_weight", [0.0, 0.3])
@pytest.mark.parametrize("arch", NETWORKS)
def test_training_loss_and_gradient_are_those_of_the_prediction(
    arch, costate_weight, van_der_pol_data, burgers_data
):
    """The training path (LQR terms built once and kept; value models reading only ``∇V̂·G``
    without the λ loss) computes the same loss and parameter gradient as ``predict``."""
    for problem, train_set, _ in (van_der_pol_data, burgers_data):
        model = _fit(arch, problem, train_set, costate_weight=costate_weight)
        params = [p for p in model.parameters() if p.requires_grad]
        tensors = training_tensors(model, train_set)
        reference = _loss_of_the_prediction(model, *(tensors[k] for k in ("x", "u", "lam", "V")))
        expected = torch.autograd.grad(reference, params)
        for _ in range(2):  # the second evaluation reads the kept LQR terms
            loss = loss_and_gradient(model, tensors, params)
            assert loss.item() == pytest.approx(reference.item(), rel=1e-13)
            for p, g in zip(params, expected, strict=True):
                torch.testing.assert_close(p.grad, g, rtol=1e-11, atol=1e-13 * g.abs().max())


@pytest.mark.parametrize("costate_weight", [0.0, 0.3])
@pytest.mark.parametrize("arch", ["v_nn", "qrnet", "sqrnet"])
def test_value_models_written_out_gradient_gives_autograds_loss(arch, costate_weight, burgers_data):
    """The value models' ``∇N`` by ``torch.autograd.grad`` (training's default) and written
    out (the evaluation's): the same loss and parameter gradient in float64, to 1e-12."""
    problem, train_set, _ = burgers_data
    results = []
    for mode in InputGradient:
        model = _fit(arch, problem, train_set, costate_weight=costate_weight)
        model.training_input_gradient = mode
        params = [p for p in model.parameters() if p.requires_grad]
        loss = loss_and_gradient(model, training_tensors(model, train_set), params)
        results.append((loss.item(), torch.cat([p.grad.reshape(-1) for p in params])))
    (loss_a, grad_a), (loss_c, grad_c) = results
    assert loss_c == pytest.approx(loss_a, rel=1e-12)
    torch.testing.assert_close(grad_c, grad_a, rtol=1e-12, atol=1e-12 * grad_a.abs().max())


@pytest.mark.parametrize("arch", ["u_qrnet", "qrnet"])
def test_float32_training_hands_back_a_float64_model(arch, van_der_pol_data):
    """A float32 run trains in float32 (its weights are float32 numbers) but the model stays
    float64: buffers untouched bit for bit, and u-QRnet's ``û(x_f) = u_f`` to 1e-12."""
    problem, train_set, test_set = van_der_pol_data
    model = _fit(arch, problem, train_set)
    buffers = {k: v.clone() for k, v in model.named_buffers()}
    untrained = _relative_error(model, test_set)
    result = train(model, train_set, TrainSettings(max_iter=100, dtype="float32"))
    assert result.iterations > 0 and _relative_error(model, test_set) < untrained
    for name, value in model.named_buffers():
        assert value.dtype == torch.float64
        assert torch.equal(value, buffers[name]), name
    for p in model.parameters():
        assert p.dtype == torch.float64
        assert torch.equal(p, p.float().double())  # float32 numbers, exactly
    if arch == "u_qrnet":
        u_goal = model.control(problem.x_f[None, :])[0]
        np.testing.assert_allclose(u_goal, problem.u_f, rtol=0, atol=1e-12)
    float64 = _fit(arch, problem, train_set)
    train(float64, train_set, TrainSettings(max_iter=100))
    assert not torch.equal(next(float64.parameters()), next(model.parameters()))


def test_training_precision_is_a_checked_setting():
    with pytest.raises(ValueError, match=r"train\.dtype.*float32, float64"):
        TrainSettings(dtype="float16")


def test_the_training_device_is_a_checked_setting_and_part_of_the_model_key():
    """``cpu``, ``cuda``, ``cuda:<n>``; a CUDA device this machine lacks is refused before any
    work; the CPU leaves the keys as they were before the setting, a GPU makes other keys."""
    from conftest import small_trial_spec

    with pytest.raises(ValueError, match=r"train\.device: must be cpu, cuda or cuda:<index>"):
        TrainSettings(device="gpu")
    missing = f"cuda:{torch.cuda.device_count()}"
    with pytest.raises(ValueError, match=rf"train\.device: {missing} is not available"):
        check_device(missing)
    check_device("cpu")
    spec = small_trial_spec()
    identity = spec.model_identity()
    assert "device" not in identity["train"]  # the CPU: the key of every existing record
    on_gpu = dataclasses.replace(spec, train=TrainSettings(max_iter=40, device="cuda"))
    assert on_gpu.model_identity()["train"]["device"] == "cuda"
    assert on_gpu.model_key() != spec.model_key() and on_gpu.key() != spec.key()


@pytest.mark.parametrize("dtype", ["float32", "float64"])
def test_training_on_an_explicit_device_copies_the_model_there_and_back(dtype, van_der_pol_data):
    """The device path, run on the CPU: a model held in another precision or on another
    device is trained as a copy there and written back; naming the CPU gives the same bits
    as the default."""
    problem, train_set, _ = van_der_pol_data
    default, explicit = (_fit("u_qrnet", problem, train_set, seed=3) for _ in range(2))
    train(default, train_set, TrainSettings(max_iter=20, dtype=dtype))
    train(explicit, train_set, TrainSettings(max_iter=20, dtype=dtype, device="cpu"))
    for a, b in zip(default.parameters(), explicit.parameters(), strict=True):
        assert a.device.type == "cpu" and a.dtype == torch.float64 and torch.equal(a, b)
    if dtype == "float32":  # a model held in float32 trains in place: the same numbers
        held32 = _fit("u_qrnet", problem, train_set, seed=3).to(torch.float32)
        train(held32, train_set, TrainSettings(max_iter=20, dtype="float32", device="cpu"))
        for a, b in zip(held32.parameters(), explicit.parameters(), strict=True):
            assert a.dtype == torch.float32 and torch.equal(a.double(), b)


def test_training_is_reproducible_and_stops_on_the_cap(van_der_pol_data):
    problem, train_set, _ = van_der_pol_data
    results, controls = [], []
    for _ in range(2):
        model = _fit("u_qrnet", problem, train_set, seed=3)
        results.append(train(model, train_set, TrainSettings(max_iter=5)))
        controls.append(model.control(train_set.x[:50]))
    np.testing.assert_array_equal(controls[0], controls[1])
    assert results[0].final_loss == results[1].final_loss
    assert results[0].iterations == 5 and not results[0].converged
    assert "LIMIT" in results[0].stop_reason.upper()


@pytest.mark.slow
@pytest.mark.parametrize("arch", ["u_qrnet", "lambda_qrnet"])
def test_small_burgers_training_beats_lqr(arch, burgers_data):
    problem, train_set, test_set = burgers_data
    lqr_error = _relative_error(make_controller("lqr", problem, solve_lqr(problem)), test_set)
    model = _fit(arch, problem, train_set)
    train(model, train_set, TrainSettings(max_iter=300))
    assert _relative_error(model, test_set) < lqr_error


def test_bad_training_inputs_are_clear_errors(van_der_pol_data, burgers_data):
    problem, train_set, _ = van_der_pol_data
    model = _fit("u_qrnet", problem, train_set)

    class Empty:
        x = np.zeros((0, 2))
        u = np.zeros((0, 1))

    with pytest.raises(ValueError, match="empty"):
        train(model, Empty())
    with pytest.raises(ValueError, match="the data have 64 states but the model expects 2"):
        train(model, burgers_data[1])
    with pytest.raises(ValueError, match="unknown training settings: lr"):
        TrainSettings.from_dict({"lr": 0.1})
    with pytest.raises(ValueError, match="max_iter"):
        TrainSettings(max_iter=0)


def test_lqr_has_nothing_to_train(van_der_pol_data):
    problem, train_set, _ = van_der_pol_data
    result = train(make_controller("lqr", problem, solve_lqr(problem)), train_set)
    assert result.iterations == 0 and result.stop_reason == "no trainable parameters"


def test_freed_memory_is_kept_for_reuse_on_glibc():
    import platform

    from src.runtime import reuse_freed_memory

    first = reuse_freed_memory()
    assert reuse_freed_memory() is first  # once per process
    if platform.libc_ver()[0] == "glibc":
        assert first is True


def test_training_runs_on_the_threads_it_was_given(van_der_pol_data):
    from threadpoolctl import threadpool_info

    problem, train_set, _ = van_der_pol_data
    model = _fit("u_qrnet", problem, train_set)
    seen = []
    loss = model.loss

    def recording_loss(*args, **kwargs):
        seen.append(max(p["num_threads"] for p in threadpool_info()))
        return loss(*args, **kwargs)

    model.loss = recording_loss
    before = [p["num_threads"] for p in threadpool_info()]
    train(model, train_set, TrainSettings(max_iter=3), threads=1)
    assert seen and max(seen) == 1  # BLAS and OpenMP pools, not only torch's
    assert [p["num_threads"] for p in threadpool_info()] == before  # restored afterwards
