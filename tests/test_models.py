import json
from pathlib import Path

import numpy as np
import pytest
import torch
from conftest import finite_difference_jacobian as fd

from src.control import saturate, solve_lqr
from src.models import ARCHITECTURES, Scaling, make_controller
from src.models.io import CorruptModelFile, load_controller, save_controller
from src.models.mlp import MLP
from src.models.value import InputGradient
from src.problems import make_problem

PROBLEMS = [("van_der_pol", {}), ("burgers", {"n_states": 8}), ("satellite", {})]
EQUILIBRIUM = ["lambda_qrnet", "u_qrnet", "sqrnet", "lambda_jac_qrnet", "u_jac_qrnet"]


def _random_model(arch, problem, seed=0):
    """A model with every parameter random (biases too) and a scaling that moves x_f."""
    rng = np.random.default_rng(seed)
    n, m = problem.n_states, problem.n_controls
    scaling = Scaling(
        x_center=rng.normal(size=n),
        x_half_range=rng.uniform(0.5, 2.0, n),
        lam_center=rng.normal(size=n),
        lam_half_range=rng.uniform(0.5, 2.0, n),
        u_center=rng.normal(size=m) * 0.1,
        u_half_range=rng.uniform(0.2, 1.0, m),
        V_max=3.0,
    )
    model = make_controller(arch, problem, solve_lqr(problem), scaling, seed=seed)
    generator = torch.Generator().manual_seed(seed)
    with torch.no_grad():
        for p in model.parameters():
            p.copy_(0.5 * torch.randn(p.shape, generator=generator, dtype=p.dtype))
    return model


@pytest.mark.parametrize(("name", "params"), PROBLEMS)
@pytest.mark.parametrize("arch", EQUILIBRIUM)
def test_goal_is_an_equilibrium_of_the_qrnet_architectures(arch, name, params):
    problem = make_problem(name, **params)
    model = _random_model(arch, problem)
    u = model.control(problem.x_f)[0]
    np.testing.assert_allclose(u, problem.u_f, rtol=0, atol=1e-12)
    assert np.abs(model.control(problem.x_f + 0.3) - problem.u_f).max() > 1e-3


@pytest.mark.parametrize("arch", ["v_nn", "qrnet", "lambda_nn", "u_nn"])
def test_plain_networks_miss_the_equilibrium(arch):
    """The property above is the architecture's, not the test's: plain networks lack it."""
    problem = make_problem("burgers", n_states=8)
    assert np.abs(_random_model(arch, problem).control(problem.x_f) - problem.u_f).max() > 1e-6


def test_saturation_keeps_u_f_slope_one_and_bounds():
    problem = make_problem("van_der_pol")
    model = _random_model("u_qrnet", problem)
    v = torch.tensor(problem.u_f, dtype=torch.float64, requires_grad=True)
    s = model.saturate(v)
    (slope,) = torch.autograd.grad(s.sum(), v)
    assert s.item() == pytest.approx(problem.u_f[0], abs=1e-15)
    assert slope.item() == pytest.approx(1.0, abs=1e-14)
    wide = torch.linspace(-50, 50, 1001, dtype=torch.float64)[:, None]
    out = model.saturate(wide).numpy()
    assert out.min() >= problem.u_min[0] and out.max() <= problem.u_max[0]
    np.testing.assert_allclose(
        out, saturate(wide.numpy(), problem.u_min, problem.u_max, problem.u_f), rtol=1e-14
    )
    # unbounded problems: identity
    burgers = _random_model("u_qrnet", make_problem("burgers", n_states=8))
    assert torch.equal(burgers.saturate(wide), wide)


@pytest.mark.parametrize(("name", "params"), PROBLEMS)
@pytest.mark.parametrize("arch", ["lambda_jac_qrnet", "u_jac_qrnet"])
def test_jac_variants_linearise_to_lqr_exactly(arch, name, params):
    problem = make_problem(name, **params)
    lqr = solve_lqr(problem)
    jac = _random_model(arch, problem).control_jacobian(problem.x_f)[0]
    np.testing.assert_allclose(jac, -lqr.K, rtol=0, atol=1e-12)
    plain = _random_model(arch.replace("_jac", ""), problem).control_jacobian(problem.x_f)[0]
    assert np.abs(plain + lqr.K).max() > 1e-3


@pytest.mark.parametrize("arch", ["v_nn", "qrnet", "sqrnet"])
def test_value_models_control_is_u_star_of_the_value_gradient(arch, rng):
    problem = make_problem("burgers", n_states=8)
    model = _random_model(arch, problem)
    x = problem.sample_initial_conditions(rng, 6)
    lam = model.costate(x)
    numeric = fd(lambda z: model.value(z)[:, None], x)[:, 0, :]
    np.testing.assert_allclose(lam, numeric, rtol=1e-6, atol=1e-8)
    np.testing.assert_allclose(model.control(x), problem.optimal_control(x, lam), rtol=1e-13)


@pytest.mark.parametrize("arch", sorted(ARCHITECTURES))
def test_control_jacobian_matches_finite_differences(arch, rng):
    problem = make_problem("van_der_pol")
    model = _random_model(arch, problem)
    x = rng.uniform(-0.3, 0.3, size=(5, 2))  # unsaturated: the clipped u* is smooth here
    np.testing.assert_allclose(
        model.control_jacobian(x), fd(model.control, x), rtol=1e-5, atol=1e-7
    )


def test_mlp_jacobian_at_a_point_is_autograd(rng):
    net = MLP(5, 3, hidden_layers=3, neurons=7, generator=torch.Generator().manual_seed(3))
    z = torch.as_tensor(rng.normal(size=5))
    value, jac = net.jacobian_at(z)
    np.testing.assert_allclose(value.detach(), net(z[None])[0].detach(), rtol=1e-14)
    expected = torch.autograd.functional.jacobian(lambda v: net(v[None])[0], z)
    np.testing.assert_allclose(jac.detach(), expected, rtol=1e-12, atol=1e-14)


def test_mlp_input_gradient_written_out_is_autograd(rng):
    net = MLP(5, 1, hidden_layers=3, neurons=7, generator=torch.Generator().manual_seed(3))
    center = torch.as_tensor(rng.normal(size=5))
    half_range = torch.as_tensor(rng.uniform(0.5, 2.0, 5))
    directions = torch.as_tensor(rng.normal(size=(5, 2)))
    x = torch.as_tensor(rng.normal(size=(9, 5))).requires_grad_(True)
    value, grad = net.value_and_input_gradient(x, center, half_range)
    expected = net(x, center, half_range)[:, 0]
    (expected_grad,) = torch.autograd.grad(expected.sum(), x)
    np.testing.assert_allclose(value.detach(), expected.detach(), rtol=1e-14)
    np.testing.assert_allclose(grad.detach(), expected_grad, rtol=1e-12, atol=1e-14)
    _, projected = net.value_and_input_gradient(x, center, half_range, directions)
    np.testing.assert_allclose(projected.detach(), expected_grad @ directions, rtol=1e-12)
    with pytest.raises(ValueError, match="scalar network"):
        MLP(5, 2, 2, 4).value_and_input_gradient(x, center, half_range)


@pytest.mark.parametrize("arch", ["v_nn", "qrnet", "sqrnet"])
def test_value_models_predict_the_same_by_either_input_gradient(arch, rng):
    problem = make_problem("burgers", n_states=8)
    model = _random_model(arch, problem)
    x = rng.normal(size=(6, 8)) * 0.5
    results = []
    for method in InputGradient:
        model.evaluation_input_gradient = method
        results.append((model.predict_arrays(x), model.control_jacobian(x)))
    (pred_a, jac_a), (pred_c, jac_c) = results
    for a, c in zip(pred_a, pred_c, strict=True):
        np.testing.assert_allclose(c, a, rtol=1e-12, atol=1e-14)
    np.testing.assert_allclose(jac_c, jac_a, rtol=1e-10, atol=1e-13)


def test_scaling_maps_training_data_to_the_unit_box(rng):
    x, lam = rng.normal(size=(50, 3)), rng.normal(size=(50, 3))
    u, V = rng.normal(size=(50, 1)), rng.uniform(0, 4, 50)
    s = Scaling.from_data(x, lam, u, V)
    z = (x - s.x_center) / s.x_half_range
    np.testing.assert_allclose([z.min(axis=0), z.max(axis=0)], [[-1] * 3, [1] * 3], atol=1e-14)
    assert s.V_max == V.max()
    with pytest.raises(ValueError, match="empty"):
        Scaling.from_data(x[:0], lam[:0], u[:0], V[:0])


def test_weights_are_seeded():
    problem = make_problem("burgers", n_states=8)
    lqr = solve_lqr(problem)
    a, b, c = (make_controller("u_qrnet", problem, lqr, seed=s) for s in (4, 4, 5))
    x = problem.sample_initial_conditions(np.random.default_rng(0), 3)
    np.testing.assert_array_equal(a.control(x), b.control(x))
    assert not np.array_equal(a.control(x), c.control(x))


@pytest.mark.parametrize("arch", sorted(ARCHITECTURES))
def test_save_and_load_reproduce_predictions_bit_for_bit(arch, tmp_path, rng):
    problem = make_problem("van_der_pol")
    model = _random_model(arch, problem)
    path = save_controller(model, tmp_path / f"{arch}.safetensors")
    loaded = load_controller(path, problem, arch=arch)
    x = problem.sample_initial_conditions(rng, 20)
    np.testing.assert_array_equal(loaded.control(x), model.control(x))
    np.testing.assert_array_equal(loaded.control_jacobian(x), model.control_jacobian(x))
    assert loaded.scaling.to_dict() == model.scaling.to_dict()
    assert not list(tmp_path.glob(".*.tmp"))  # atomic write leaves no temporary behind


def test_loading_refuses_other_problems_architectures_and_garbage(tmp_path):
    problem = make_problem("van_der_pol")
    path = save_controller(_random_model("u_qrnet", problem), tmp_path / "m.safetensors")
    with pytest.raises(ValueError, match="saved for problem"):
        load_controller(path, make_problem("burgers", n_states=8))
    with pytest.raises(ValueError, match="saved for problem"):
        load_controller(path, make_problem("van_der_pol", mu=1.0))
    with pytest.raises(ValueError, match="holds architecture 'u_qrnet', not 'lambda_qrnet'"):
        load_controller(path, problem, arch="lambda_qrnet")
    garbage = tmp_path / "garbage.safetensors"
    garbage.write_bytes(path.read_bytes()[:100])
    with pytest.raises(ValueError, match="not a readable controller file"):
        load_controller(garbage, problem)


def _tensor_data_offsets(path):
    """Byte offsets and sizes of the stored tensors' data inside a safetensors file (an
    8-byte header length, the JSON header, then the data)."""
    raw = Path(path).read_bytes()
    length = int.from_bytes(raw[:8], "little")
    header = json.loads(raw[8 : 8 + length])
    for name, entry in header.items():
        if name != "__metadata__":
            begin, end = entry["data_offsets"]
            if end - begin >= 8:
                yield 8 + length + begin, end - begin


def test_a_flipped_byte_in_a_model_file_is_detected(tmp_path):
    """safetensors reads the bytes as they are: without the file's checksum a flipped byte in
    a weight loads silently as another model."""
    problem = make_problem("van_der_pol")
    model = _random_model("u_qrnet", problem)
    path = save_controller(model, tmp_path / "m.safetensors", extra={"training": {"seconds": 1.5}})
    original = path.read_bytes()
    offsets = list(_tensor_data_offsets(path))
    assert offsets
    for start, size in offsets:
        data = bytearray(original)
        data[start + size // 2] ^= 0x01
        path.write_bytes(bytes(data))
        with pytest.raises(CorruptModelFile, match="does not match its checksum"):
            load_controller(path, problem)
    path.write_bytes(original)
    load_controller(path, problem)  # the intact file loads


def test_loading_a_model_never_writes_into_the_problem(tmp_path):
    """Buffers are copies: a state dict loaded into the model leaves the problem as it was."""
    problem = make_problem("van_der_pol")
    model = _random_model("u_qrnet", problem)
    with torch.no_grad():
        for buffer in model.buffers():
            buffer.add_(0.5)
    np.testing.assert_array_equal(problem.u_max, [1.0])
    np.testing.assert_array_equal(problem.x_f, [0.0, 0.0])
    state = {k: v.clone() for k, v in model.state_dict().items()}
    state["u_max"].fill_(0.5)
    fresh = make_controller("u_qrnet", problem, solve_lqr(problem))
    fresh.load_state_dict(state)
    assert float(fresh.u_max) == 0.5 and problem.u_max[0] == 1.0


def test_bad_architectures_and_sizes_are_clear_errors():
    problem = make_problem("van_der_pol")
    lqr = solve_lqr(problem)
    with pytest.raises(ValueError, match="unknown architecture 'resnet'; available: lambda_jac"):
        make_controller("resnet", problem, lqr)
    with pytest.raises(ValueError, match="MLP sizes must be positive"):
        make_controller("u_qrnet", problem, lqr, neurons=0)
    with pytest.raises(ValueError, match=r"unknown arch settings: width \(known: costate_weight"):
        make_controller("u_qrnet", problem, lqr, width=3)
    with pytest.raises(ValueError, match=r"arch\.neurons: must be an integer, got 8\.5"):
        make_controller("u_qrnet", problem, lqr, neurons=8.5)


def test_every_architecture_has_a_config_that_builds_it():
    from omegaconf import OmegaConf

    conf = Path(__file__).resolve().parents[1] / "conf" / "arch"
    assert {p.stem for p in conf.glob("*.yaml")} == set(ARCHITECTURES)
    problem = make_problem("burgers", n_states=8)
    lqr = solve_lqr(problem)
    for path in conf.glob("*.yaml"):
        params = OmegaConf.to_container(OmegaConf.load(path))
        name = params.pop("name")
        assert name == path.stem
        model = make_controller(name, problem, lqr, **params)
        assert (
            model.name == name
            and model.hyperparameters().items() >= {k: v for k, v in params.items()}.items()
        )
