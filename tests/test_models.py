import numpy as np
import pytest
import torch

import mbpge
from mbpge.config import check_config
from mbpge.models import AnchoredEnsemble, DynamicsConfig, DynamicsModel


def linear_problem(seed=0, N=40, d=3, o=2):
    g = torch.Generator().manual_seed(seed)
    X = torch.randn(N, d, generator=g)
    Y = X @ torch.randn(d, o, generator=g) + 0.3 * torch.randn(N, o, generator=g)
    return X, Y


def closed_form_map(X, Y, theta0, noise_var, prior_var):
    """(X^T X + noise_var Sigma^-1)^-1 (X^T Y + noise_var Sigma^-1 theta0), bias as a column."""
    Xt = torch.cat([X, torch.ones(len(X), 1)], 1).double()
    G = torch.eye(Xt.shape[1], dtype=torch.float64) * noise_var / prior_var
    return torch.linalg.solve(Xt.T @ Xt + G, Xt.T @ Y.double() + G @ theta0.double())


def member_params(ens):
    """[K, d + 1, o] parameters (weights then bias) of a linear ensemble."""
    return torch.cat([ens.weights[0], ens.biases[0]], 1).detach().double()


def anchor_params(ens):
    return torch.cat([ens.anchor_w0, ens.anchor_b0], 1).double()


def test_prior_and_anchors():
    ens = AnchoredEnsemble(
        30,
        20,
        hidden=(50,),
        ensemble_size=400,
        noise_var=1e-5,
        generator=torch.Generator().manual_seed(0),
    )
    for (w0, b0), (a, b) in zip(ens.anchors(), [(30, 50), (50, 20)], strict=True):
        var = 2.0 / (a + b)  # Xavier prior on weights and biases
        assert w0.var().item() == pytest.approx(var, rel=0.03)
        assert b0.var().item() == pytest.approx(var, rel=0.1)
        assert w0.shape == (400, a, b)
    # initial parameters are the anchors; training does not move the anchors
    assert torch.equal(ens.weights[0], ens.anchor_w0)
    X, Y = torch.randn(64, 30), torch.randn(64, 20)
    a0 = ens.anchor_w0.clone()
    ens.fit(X, Y, epochs=2, batch_size=32, lr=1e-2)
    assert torch.equal(ens.anchor_w0, a0) and not torch.equal(ens.weights[0], a0)


@pytest.mark.parametrize("anchor_path", ["fused into Adam", "eq. 13 by autograd"])
def test_linear_members_equal_closed_form_map(anchor_path):
    """Both ways of taking eq. 13's step reach the closed-form MAP: make_optimizer's per-layer
    Adam (anchor in weight_decay) and any other optimiser (the loss differentiated as written)."""
    X, Y = linear_problem()
    noise_var = 0.5  # large enough that the anchor visibly pulls each member
    ens = AnchoredEnsemble(
        3,
        2,
        hidden=(),
        ensemble_size=4,
        noise_var=noise_var,
        generator=torch.Generator().manual_seed(1),
    )
    # lr 0.01: Adam settles to ~1e-6 of the optimum whatever the (full-batch) sample order
    # any layout but one [w, b] group per layer takes the explicit path; here: [b, w]
    other = torch.optim.Adam(list(ens.parameters())[::-1], lr=0.01)
    opt = None if anchor_path == "fused into Adam" else other
    assert (ens._fuse_anchor_into(opt or ens.make_optimizer(0.01), len(X)) is None) == (
        opt is not None
    )
    ens.fit(
        X,
        Y,
        epochs=3000,
        batch_size=len(X),
        lr=0.01,
        generator=torch.Generator().manual_seed(0),
        optimizer=opt,
    )
    prior_var = 2.0 / (3 + 2)
    got, anchors = member_params(ens), anchor_params(ens)
    least_squares = closed_form_map(X, Y, torch.zeros(4, 2), 1e-12, prior_var)
    for k in range(4):
        ref = closed_form_map(X, Y, anchors[k], noise_var, prior_var)
        torch.testing.assert_close(got[k], ref, rtol=0, atol=1e-5)
        assert (ref - least_squares).abs().max() > 1e-2  # the anchor term matters here
    assert (got[0] - got[1]).abs().max() > 1e-2  # members differ through their anchors


@pytest.mark.parametrize("anchored", [True, False])
def test_fused_step_equals_eq13_loss_and_gradient(anchored):
    """The fast path (data term by autograd, anchor gradient folded into Adam's weight_decay)
    takes the same steps as differentiating eq. 13 (``AnchoredEnsemble.loss``) as written, and
    the gradient it hands Adam is eq. 13's gradient."""
    g = torch.Generator().manual_seed(0)
    X, Y = torch.randn(300, 6, generator=g), torch.randn(300, 4, generator=g)

    def make():
        ens = AnchoredEnsemble(
            6,
            4,
            hidden=(16, 16),
            ensemble_size=3,
            noise_var=0.3,
            generator=torch.Generator().manual_seed(1),
        )
        if not anchored:
            ens.unanchor(1e-2)
        g_move = torch.Generator().manual_seed(3)
        with torch.no_grad():  # move off the anchors so the anchor term has a gradient
            for p in ens.parameters():
                p.add_(0.1 * torch.randn(p.shape, generator=g_move))
        return ens

    # the gradient: loss() by autograd == data-term gradient + 2 Gamma (theta - theta_0) / N
    ens = make()
    xb, yb = X[:64].expand(3, 64, 6), Y[:64].expand(3, 64, 4)
    params = [p for layer in zip(ens.weights, ens.biases, strict=True) for p in layer]
    ref = torch.autograd.grad(ens.loss(xb, yb, 300).sum(), params)
    data = torch.autograd.grad(ens.data_loss(xb, yb).sum(), params)
    anchors = [t for pair in ens.anchors() for t in pair]
    gammas = [gm for gm in ens.gammas for _ in range(2)]
    for r, d, p, p0, gm in zip(ref, data, params, anchors, gammas, strict=True):
        torch.testing.assert_close(r, d + 2 * gm * (p - p0).detach() / 300, rtol=1e-5, atol=1e-7)
    # the steps: 20 Adam steps of each path from the same start and data order
    runs = []
    for fused in (True, False):
        ens = make()
        h = ens.fit(
            X,
            Y,
            epochs=4,
            batch_size=64,
            lr=1e-2,
            generator=torch.Generator().manual_seed(2),
            fused=fused,
        )
        runs.append((ens, h))
    (a, ha), (b, hb) = runs
    for p, q in zip(a.parameters(), b.parameters(), strict=True):
        torch.testing.assert_close(p, q, rtol=1e-4, atol=1e-5)
    assert (ha["steps"], hb["steps"]) == (20, 20)


@pytest.mark.slow
def test_linear_ensemble_mean_approaches_posterior_mean():
    X, Y = linear_problem(seed=2, N=10)
    noise_var, K = 0.5, 512
    ens = AnchoredEnsemble(
        3,
        2,
        hidden=(),
        ensemble_size=K,
        noise_var=noise_var,
        generator=torch.Generator().manual_seed(3),
    )
    ens.fit(
        X, Y, epochs=2500, batch_size=len(X), lr=0.03, generator=torch.Generator().manual_seed(0)
    )
    prior_var = 2.0 / 5
    posterior_mean = closed_form_map(X, Y, torch.zeros(4, 2), noise_var, prior_var)
    theta = member_params(ens)
    errors = {k: (theta[:k].mean(0) - posterior_mean).norm().item() for k in (4, 32, 512)}
    assert errors[512] < errors[32] < errors[4]
    assert errors[512] < 0.35 * errors[4]  # ~1/sqrt(K) shrinkage (sqrt(4/512) = 0.09)
    # spread of the members: theta_MAP = A^-1 (X^T Y / s2 + P^-1 theta0) is linear in theta0, so
    # with anchors from the prior P (eq. 11's approximation) Cov = A^-1 P^-1 A^-1 (Pearce et al.)
    Xt = torch.cat([X, torch.ones(len(X), 1)], 1).double()
    P_inv = torch.eye(4).double() / prior_var
    A_inv = torch.linalg.inv(Xt.T @ Xt / noise_var + P_inv)
    cov = A_inv @ P_inv @ A_inv
    np.testing.assert_allclose(theta[:, :, 0].var(0).numpy(), cov.diag().numpy(), rtol=0.2)


def test_predict_and_sample_follow_eq14_eq15():
    ens = AnchoredEnsemble(
        2,
        3,
        hidden=(16,),
        ensemble_size=5,
        noise_var=1e-3,
        generator=torch.Generator().manual_seed(0),
    )
    x = torch.randn(7, 2)
    f = ens.members(x)
    assert f.shape == (5, 7, 3)
    mean, var = ens.predict(x)
    torch.testing.assert_close(mean, f.mean(0))
    torch.testing.assert_close(var, 1e-3 + f.var(0, unbiased=False))
    draws = torch.stack([ens.sample(x, torch.Generator().manual_seed(i)) for i in range(4000)])
    torch.testing.assert_close(draws.mean(0), mean, atol=0.08 * var.sqrt().max().item(), rtol=0)
    torch.testing.assert_close(draws.var(0), var, rtol=0.1, atol=0)
    a = ens.sample(x, torch.Generator().manual_seed(5))
    torch.testing.assert_close(a, ens.sample(x, torch.Generator().manual_seed(5)), rtol=0, atol=0)


@pytest.mark.parametrize("activation", ["relu", "tanh", "silu"])
def test_batched_members_match_per_member_reference(activation):
    """The stacked, chunked, in-place forward equals a plain per-member MLP, values and grads."""
    from mbpge.models.ensemble import ACTIVATIONS, PREDICT_CHUNK

    ens = AnchoredEnsemble(
        3,
        2,
        hidden=(8, 6),
        ensemble_size=3,
        activation=activation,
        generator=torch.Generator().manual_seed(0),
    )
    act = ACTIVATIONS[activation]

    def reference(k, x):
        h = x
        for i, (w, b) in enumerate(zip(ens.weights, ens.biases, strict=True)):
            h = h @ w[k] + b[k, 0]
            h = act(h) if i < len(ens.weights) - 1 else h
        return h

    x = torch.randn(PREDICT_CHUNK * 2 + 17, 3, generator=torch.Generator().manual_seed(1))
    ref = torch.stack([reference(k, x) for k in range(3)])
    torch.testing.assert_close(ens.members(x), ref, rtol=1e-5, atol=1e-6)
    xk = x[:40].expand(3, 40, 3)  # one batch per member, with gradients through the forward
    ens(xk).pow(2).sum().backward()
    got = [p.grad.clone() for p in ens.parameters()]
    ens.zero_grad()
    sum(reference(k, x[:40]).pow(2).sum() for k in range(3)).backward()
    for a, b in zip(got, [p.grad for p in ens.parameters()], strict=True):
        torch.testing.assert_close(a, b, rtol=1e-5, atol=1e-6)


def test_toy_gap_uncertainty():
    g = torch.Generator().manual_seed(0)
    x = torch.cat(
        [torch.rand(100, 1, generator=g) * 2 - 3, torch.rand(100, 1, generator=g) * 2 + 1]
    )
    y = torch.sin(x) + 0.03 * torch.randn(x.shape, generator=g)
    ens = AnchoredEnsemble(1, 1, hidden=(50, 50), ensemble_size=10, noise_var=1e-3, generator=g)
    ens.fit(x, y, epochs=300, batch_size=50, lr=3e-3, generator=g)
    on_data = ens.predict(x)[1].mean().item()
    in_gap = ens.predict(torch.linspace(-0.5, 0.5, 50)[:, None])[1].mean().item()
    outside = torch.cat([torch.linspace(-6, -5, 25), torch.linspace(5, 6, 25)])[:, None]
    assert in_gap > 4 * on_data
    assert ens.predict(outside)[1].mean().item() > 50 * on_data


def test_ensemble_bad_input():
    ens = AnchoredEnsemble(2, 1, hidden=(4,), ensemble_size=2)
    with pytest.raises(ValueError, match=r"\[N, 2\]"):
        ens.fit(torch.zeros(5, 3), torch.zeros(5, 1), epochs=1, batch_size=2)
    with pytest.raises(ValueError, match="activation"):
        AnchoredEnsemble(2, 1, hidden=(4,), activation="gelu6")


def test_dynamics_model_beats_no_change_on_hopper(hopper_narrow_dataset):
    task, D = hopper_narrow_dataset
    model = DynamicsModel(
        12,
        3,
        DynamicsConfig(hidden=(128, 128)),
        task.position_dims,
        torch.Generator().manual_seed(0),
    )
    stats = model.fit(D)
    # held-out RMSE of the next state: far below "s_{t+1} = s_t"
    assert stats["model_rmse"] < 0.5 * stats["model_rmse_no_change"]
    assert stats["model_rmse_normalized"] < 0.6 * stats["model_rmse_no_change_normalized"]
    assert 0.3 < stats["model_coverage_1sigma"] <= stats["model_coverage_2sigma"] <= 1
    # warm start: a refit continues from the current weights and respects the step cap
    model.config.max_steps = 20
    w = model.main.ens.weights[0].detach().clone()
    again = model.fit(D)
    assert again["model_steps"] <= 20 and model.main.n_fits == 2
    assert (model.main.ens.weights[0] - w).abs().max() < 0.05  # small move, not a re-init


def test_dynamics_step_shapes_and_determinism(hopper_narrow_dataset):
    task, D = hopper_narrow_dataset
    model = DynamicsModel(
        12,
        3,
        DynamicsConfig(hidden=(32,), max_epochs=2),
        task.position_dims,
        torch.Generator().manual_seed(0),
    )
    model.fit(D)
    s, a = torch.randn(1000, 12), torch.rand(1000, 3) * 2 - 1
    s1 = model.step(s, a, generator=torch.Generator().manual_seed(0))  # f0
    s2 = model.step(s1, a, s, a, generator=torch.Generator().manual_seed(1))
    assert s1.shape == s2.shape == (1000, 12)
    again = model.step(s1, a, s, a, generator=torch.Generator().manual_seed(1))
    torch.testing.assert_close(s2, again, rtol=0, atol=0)
    other = model.step(s1, a, s, a, generator=torch.Generator().manual_seed(2))
    assert not torch.equal(s2, other)
    mean1 = model.step(s1, a, s, a, sample=False)
    torch.testing.assert_close(mean1, model.step(s1, a, s, a, sample=False), rtol=0, atol=0)
    # the x position is not an input: shifting x shifts the prediction by the same amount
    shift = torch.zeros(12)
    shift[0] = 3.0
    torch.testing.assert_close(
        model.step(s1 + shift, a, s + shift, a, sample=False), mean1 + shift, rtol=0, atol=1e-5
    )


def test_bf16_auto_is_resolved_for_the_machine():
    from mbpge.hardware import native_bf16, resolve_bf16

    assert resolve_bf16("auto") == native_bf16() and resolve_bf16(True) is True
    cfg = mbpge.MBPGEConfig(model=DynamicsConfig(hidden=(8,), first_hidden=(4,), bf16="auto"))
    agent = mbpge.MBPGE("Hopper", cfg, seed=0)
    assert agent.config.model.bf16 is native_bf16()  # recorded as the choice made
    assert agent.model.main.ens.bf16 is native_bf16() and agent.model.first.ens.bf16 is False
    heads = mbpge.MBPGE("InvertedPendulum-v5", cfg, seed=0).model
    assert heads.reward_head.ens.bf16 is native_bf16() is heads.termination_head.ens.bf16
    assert cfg.model.bf16 == "auto"  # the caller's config is not modified
    with pytest.raises(ValueError, match="bf16"):
        resolve_bf16("maybe")


def test_fit_max_steps_overrides_the_refit_rule(hopper_narrow_dataset):
    """DynamicsModel.fit(D, max_steps) caps that one fit (the first included); later refits
    follow the config again."""
    task, D = hopper_narrow_dataset
    cfg = DynamicsConfig(hidden=(16,), first_hidden=(8,), max_epochs=50, max_steps=2)
    model = DynamicsModel(
        task.obs_dim, task.act_dim, cfg, task.position_dims, torch.Generator().manual_seed(0)
    )
    assert model.fit(D, max_steps=7)["model_steps"] == 7  # a first fit is otherwise uncapped
    assert model.fit(D)["model_steps"] == 2


@pytest.mark.parametrize("bf16", [False, True])
def test_calibration_from_the_fits_last_pass_equals_a_fresh_pass(hopper_narrow_dataset, bf16):
    """The fit scores the hold-out from its own GL pass (the members' predictions with the
    weights each was given back); the numbers equal a separate pass after the fit, for a
    first fit run to early stopping and for a capped warm refit."""
    task, D = hopper_narrow_dataset
    cfg = DynamicsConfig(hidden=(32, 32), first_hidden=(8,), max_epochs=4, max_steps=7, bf16=bf16)
    model = DynamicsModel(
        task.obs_dim, task.act_dim, cfg, task.position_dims, torch.Generator().manual_seed(0)
    )
    for _ in range(2):  # the first fit, then a warm refit cut by the step budget
        stats = model.fit(D)
        _, val = D.split(model.config.holdout_every)
        fresh = model.calibration(val)
        assert {k: stats[f"model_{k}"] for k in fresh} == fresh


def test_dataset_split_holds_out_whole_trajectories():
    from mbpge.data import Trajectory, TransitionDataset

    def traj(i):
        return Trajectory(
            np.full((3, 2), i, np.float32),
            np.zeros((2, 1), np.float32),
            np.zeros(2, np.float32),
            np.zeros(2, np.float32),
            False,
            True,
        )

    def ids(d):
        return [int(t.obs[0, 0]) for t in d.trajectories]

    D = TransitionDataset()
    D.add([traj(i) for i in range(25)], -1, 1)
    train, val = D.split(10)
    assert ids(val) == [9, 19] and ids(train) == [i for i in range(25) if i not in (9, 19)]
    small = TransitionDataset()
    small.add([traj(i) for i in range(3)], -1, 1)
    assert [ids(x) for x in small.split(10)] == [[0, 1], [2]]  # none due yet: the last one
    one = TransitionDataset()
    one.add([traj(7)], -1, 1)
    assert [ids(x) for x in one.split(10)] == [[7], [7]]  # nothing to hold out


@pytest.mark.parametrize(
    ("field", "value", "allowed"),
    [
        ("hidden", [], "non-empty list"),
        ("first_hidden", [8, 0], "non-empty list"),
        ("ensemble_size", 0, "integer from 1 to 2147483647"),
        ("ensemble_size", True, "integer from 1 to 2147483647"),
        ("max_steps", 2.5, "or null"),
        ("noise_var", 0.0, "> 0"),
        ("weight_decay", -1e-4, ">= 0"),
        ("bf16", 1, "'auto'"),
        ("variance", "full", "'per_dim' or 'isotropic'"),
        ("anchored", "yes", "true or false"),
        ("preset", "huge", "'paper'"),
    ],
)
def test_dynamics_config_names_the_field_and_what_is_allowed(field, value, allowed):
    from mbpge.config import ConfigError

    cfg = DynamicsConfig(**{field: value})
    with pytest.raises(ConfigError, match=rf"DynamicsConfig\.{field} = .* allowed: .*{allowed}"):
        check_config(cfg)
    check_config(DynamicsConfig(max_steps=None, bf16="auto", hidden=None))  # valid neighbours


def test_scoring_hand_worked():
    from mbpge.models.scoring import classification_scores, regression_scores

    pred = torch.tensor([True, True, False, False, True])
    true = torch.tensor([True, False, True, False, True])
    s = classification_scores(pred, true)  # tp 2, predicted 3, positives 3
    assert s == pytest.approx({"precision": 2 / 3, "recall": 2 / 3, "f1": 2 / 3, "positives": 3.0})
    r = regression_scores(torch.tensor([1.0, 2.0]), torch.tensor([1.0, 4.0]), torch.tensor([0.0]))
    assert r == pytest.approx({"rmse": (4 / 2) ** 0.5, "rmse_constant": (17 / 2) ** 0.5})


def test_a_numpy_integer_ensemble_size_is_an_integer():
    import numpy as np

    from mbpge.models import AnchoredEnsemble

    assert AnchoredEnsemble(3, 2, ensemble_size=np.int64(2)).K == 2


def test_the_ensemble_takes_numpy_as_the_usage_example_calls_it():
    """docs/usage.md's example with NumPy arrays (issue 52 item 26): fit trains, predict gives
    NumPy arrays equal to the tensor path's; a non-numeric input is a one-line TypeError."""
    import numpy as np
    import pytest
    import torch

    from mbpge.models import AnchoredEnsemble

    rng = np.random.default_rng(0)
    X, Y = rng.normal(size=(64, 3)), rng.normal(size=(64, 2))
    ens = AnchoredEnsemble(3, 2, hidden=(8, 8), ensemble_size=2)
    ens.fit(X, Y, epochs=2, batch_size=16, lr=1e-3, generator=torch.Generator().manual_seed(0))
    mean, var = ens.predict(X[:5])
    assert isinstance(mean, np.ndarray) and mean.shape == var.shape == (5, 2)
    t_mean, t_var = ens.predict(torch.as_tensor(X[:5], dtype=torch.float32))
    np.testing.assert_array_equal(mean, t_mean.numpy())
    np.testing.assert_array_equal(var, t_var.numpy())
    with pytest.raises(TypeError, match="a NumPy array or a nested list of numbers"):
        ens.predict("rows")
    # a float64 tensor is read as float32, as the members are (it was a torch dtype error)
    np.testing.assert_array_equal(ens.predict(torch.as_tensor(X[:5]))[0].numpy(), mean)
    # sizes the members cannot have, and a batch of none, are one-line errors (the QA probe)
    allowed = "is invalid; allowed: an integer from 1 to"
    for bad, says in (({"hidden": (-1,)}, f"hidden = -1 {allowed}"),
                      ({"in_dim": 0}, f"in_dim = 0 {allowed}")):  # fmt: skip
        with pytest.raises(ValueError, match=says):
            AnchoredEnsemble(**{"in_dim": 3, "out_dim": 2, **bad})
    with pytest.raises(ValueError, match="batch_size = 0 is invalid; allowed: an integer from 1"):
        ens.fit(X, Y, epochs=1, batch_size=0, lr=1e-3)


def test_one_input_predicts_its_own_row_and_a_wrong_shape_is_one_error():
    """QA (issue 52): a 1-D input broadcast against the members' biases into a [K, out] of
    wrong values; a 3-D input of another member count was a raw torch error."""
    ens = AnchoredEnsemble(3, 2, hidden=(8, 8), ensemble_size=5,
                           generator=torch.Generator().manual_seed(0))  # fmt: skip
    x = np.array([0.1, -0.2, 0.3], np.float32)
    mean, var = ens.predict(x)
    row_mean, row_var = ens.predict(x[None])
    assert mean.shape == var.shape == (2,)
    np.testing.assert_array_equal(mean, row_mean[0])
    np.testing.assert_array_equal(var, row_var[0])
    with pytest.raises(ValueError, match=r"\[5, B, 3\]"):
        ens(torch.zeros(2, 4, 3))
    with pytest.raises(ValueError, match="predict takes"):
        ens.predict(np.zeros((2, 4, 3), np.float32))


def test_fitting_non_finite_data_is_refused_before_the_weights_change():
    ens = AnchoredEnsemble(3, 2, hidden=(8,), ensemble_size=2,
                           generator=torch.Generator().manual_seed(0))  # fmt: skip
    before = [w.detach().clone() for w in ens.weights]
    X, Y = np.full((16, 3), np.nan, np.float32), np.zeros((16, 2), np.float32)
    with pytest.raises(ValueError, match="X holds non-finite"):
        ens.fit(X, Y, epochs=1, batch_size=8)
    with pytest.raises(ValueError, match="validation Y holds non-finite"):
        ens.fit(
            Y @ np.zeros((2, 3), np.float32),
            Y,
            epochs=1,
            batch_size=8,
            validation=(np.zeros((4, 3), np.float32), np.full((4, 2), np.inf, np.float32)),
        )
    assert all(torch.equal(w, b) for w, b in zip(ens.weights, before, strict=True))


def test_validation_data_of_another_shape_is_refused_not_broadcast():
    """QA (issue 52): a validation Y of one column was broadcast (a wrong validation loss), an
    empty one scored a perfect 0 for early stopping."""
    ens = AnchoredEnsemble(3, 2, hidden=(8,), ensemble_size=2,
                           generator=torch.Generator().manual_seed(0))  # fmt: skip
    X, Y = np.zeros((16, 3), np.float32), np.zeros((16, 2), np.float32)
    for Xv, Yv in ((X[:4], Y[:4, :1]), (X[:4], Y[:1]), (X[:0], Y[:0]), (X[:2], Y[:4])):
        with pytest.raises(ValueError, match=r"validation must be \(X \[Nv, 3\], Y \[Nv, 2\]\)"):
            ens.fit(X, Y, epochs=1, batch_size=8, validation=(Xv, Yv))


def test_integer_and_boolean_tensors_are_read_as_numbers_and_complex_ones_refused():
    """The third QA pass: int or bool torch tensors gave raw dtype errors (NumPy ones worked)."""
    ens = AnchoredEnsemble(3, 2, hidden=(8,), ensemble_size=2,
                           generator=torch.Generator().manual_seed(0))  # fmt: skip
    X, Y = torch.ones(8, 3, dtype=torch.int64), torch.zeros(8, 2, dtype=torch.bool)
    ens.fit(X, Y, epochs=1, batch_size=4)
    mean, _ = ens.predict(X)
    torch.testing.assert_close(mean, ens.predict(X.float())[0])
    with pytest.raises(TypeError, match="must hold real numbers"):
        ens.predict(torch.ones(2, 3, dtype=torch.complex64))


def test_the_ensembles_arguments_are_refused_in_one_line_each():
    """QA pass 3 (issue 52): X=None was called "non-finite"; a validation of one or three
    parts, or a dict, was an IndexError, a KeyError or accepted; epochs, max_steps, lr and
    hidden were not checked; a wrong width past 1024 rows named the chunk's shape."""
    g = torch.Generator().manual_seed(0)
    ens = AnchoredEnsemble(3, 2, hidden=(8,), ensemble_size=2, generator=g)
    X, Y = np.zeros((16, 3), np.float32), np.zeros((16, 2), np.float32)
    for bad in (None, "rows", [["a", "b", "c"]], np.zeros((4, 3), complex), {"x": 1}):
        with pytest.raises(TypeError, match="X must be a torch tensor, a NumPy array or a nest"):
            ens.fit(bad, Y, epochs=1, batch_size=8)
    for bad in ((X[:4],), (X[:4], Y[:4], Y[:4]), {"X": X[:4], "Y": Y[:4]}, X[:4]):
        with pytest.raises(ValueError, match=r"validation must be a pair \(X_val, Y_val\)"):
            ens.fit(X, Y, epochs=1, batch_size=8, validation=bad)
    allowed = "is invalid; allowed: an integer from 1 to 2147483647 \\(2\\*\\*31 - 1\\)"
    for options, says in (({"epochs": 0}, f"epochs = 0 {allowed}"),
                          ({"epochs": 1.5}, f"epochs = 1.5 {allowed}"),
                          ({"epochs": 10**30}, f"epochs = 10{{30}} {allowed}"),
                          ({"epochs": 1, "max_steps": -2}, f"max_steps = -2 {allowed}, or null"),
                          ({"epochs": 1, "lr": -1e-3}, "lr = -0.001 is invalid; allowed: a num"),
                          ({"epochs": 1, "lr": "fast"}, "lr = 'fast' is invalid")):  # fmt: skip
        with pytest.raises(ValueError, match=says):
            ens.fit(X, Y, batch_size=8, **options)
    before = [w.detach().clone() for w in ens.weights]
    assert all(torch.equal(w, b) for w, b in zip(ens.weights, before, strict=True))
    fit = ens.fit(X, Y, epochs=np.int64(2), batch_size=8, lr=np.float32(1e-3), max_steps=3)
    assert fit.steps == 3  # NumPy numbers serve; the step cap holds
    for hidden in (64, "64", [[8, 8]], None):
        with pytest.raises(ValueError, match="hidden = .* is invalid; allowed: a list of layer"):
            AnchoredEnsemble(3, 2, hidden=hidden)
    assert AnchoredEnsemble(3, 2, hidden=(), ensemble_size=2).hidden == ()  # linear members
    with pytest.raises(ValueError, match=r"predict takes \[B, 3\] .* got \(2000, 4\)"):
        ens.predict(np.zeros((2000, 4), np.float32))


def test_the_ensembles_other_arguments_are_refused_and_a_diverged_fit_is_a_stop():
    """The fourth QA pass: scalar data was an IndexError; noise_var as text a raw comparison
    error (inf and True accepted); a NumPy generator or huge sizes torch's randn signatures;
    bf16 'no' read as true; device 'gpu', optimizer 'adam', early_stopping 5, members [5] raw
    errors; sample of a NumPy array a TypeError; lr 1e300 ended with NaN weights, silently."""
    from mbpge.errors import NonFiniteError

    g = torch.Generator().manual_seed(0)
    ens = AnchoredEnsemble(3, 2, hidden=(8,), ensemble_size=2, generator=g)
    X, Y = np.random.default_rng(0).normal(size=(16, 3)), np.zeros((16, 2))
    with pytest.raises(ValueError, match=r"X must be \[N, 3\] and Y \[N, 2\], got \(\) and"):
        ens.fit(1.0, 2.0, epochs=1, batch_size=8)
    for options, says in (({"noise_var": "1e-3"}, "noise_var = '1e-3' is invalid; allowed: a n"),
                          ({"noise_var": float("inf")}, "noise_var = inf is invalid"),
                          ({"noise_var": True}, "noise_var = True is invalid"),
                          ({"hidden": (10**30,)}, r"hidden = 10{30} is invalid; allowed: an "
                                                  "integer from 1 to 2147483647"),
                          ({"ensemble_size": 10**30}, "ensemble_size = 10{30} is invalid"),
                          ({"device": "gpu"}, "device = 'gpu' is not usable")):  # fmt: skip
        with pytest.raises(ValueError, match=says):
            AnchoredEnsemble(3, 2, **{"hidden": (8,), **options})
    for options, says in (({"bf16": "no"}, "bf16 must be True or False"),
                          ({"generator": np.random.default_rng(0)}, "generator mus")):  # fmt: skip
        with pytest.raises(TypeError, match=says):
            AnchoredEnsemble(3, 2, hidden=(8,), **options)
    for options, says in (({"optimizer": "adam"}, "optimizer must be a torch.optim.Optimizer"),
                          ({"early_stopping": 5}, "early_stopping must be an EarlyStopping"),
                          ({"fused": "no"}, "fused must be True or False"),
                          ({"generator": 0}, "generator must be a torch.Generator")):  # fmt: skip
        with pytest.raises(TypeError, match=says):
            ens.fit(X, Y, epochs=1, batch_size=8, validation=(X[:4], Y[:4]), **options)
    with pytest.raises(
        ValueError,
        match=r"members = \[5\]; allowed: a non-empty list of integer member indices from 0 to 1",
    ):
        ens(torch.zeros(4, 3), members=[5])
    draw = ens.sample(X[:4].astype(np.float32), torch.Generator().manual_seed(1))
    assert isinstance(draw, np.ndarray) and draw.shape == (4, 2)  # NumPy in, NumPy out
    with pytest.raises(NonFiniteError, match="the fit diverged: the members' weights are no"):
        ens.fit(X * 1e30, Y + 1e30, epochs=2, batch_size=8, lr=1e300)


def test_the_ensembles_remaining_entry_points_check_their_arguments():
    """The fifth QA pass: an optimizer over other parameters trained nothing, silently;
    EarlyStopping took strips 0 (one epoch) and a NaN threshold (never stops); forward and
    member_mse took no NumPy input, members 1 or [] were raw errors or an empty result;
    activation ['relu'], unanchor(-1), make_optimizer('x'), a 401-digit noise_var and targets
    whose squares overflow (an inf loss) went through or gave raw errors."""
    from mbpge.errors import NonFiniteError
    from mbpge.models.ensemble import EarlyStopping

    g = torch.Generator().manual_seed(0)
    ens = AnchoredEnsemble(3, 2, hidden=(8,), ensemble_size=2, generator=g)
    X, Y = np.random.default_rng(0).normal(size=(16, 3)), np.zeros((16, 2))
    other = torch.optim.SGD([torch.nn.Parameter(torch.zeros(1))], lr=0.1)
    with pytest.raises(ValueError, match="optimizer does not hold this ensemble's parameters"):
        ens.fit(X, Y, epochs=1, batch_size=8, optimizer=other)
    ens.fit(X, Y, epochs=1, batch_size=8, optimizer=ens.make_optimizer(1e-3))  # its own: fine
    for kwargs, says in (({"strips": 0}, "strips = 0 is invalid"),
                         ({"threshold": float("nan")}, "threshold = nan is invalid"),
                         ({"threshold": "5"}, "threshold = '5' is invalid")):  # fmt: skip
        with pytest.raises(ValueError, match=says):
            EarlyStopping(**kwargs)
    rows = X[:4].astype(np.float32)
    torch.testing.assert_close(ens(rows), ens(torch.as_tensor(rows)))  # NumPy in forward
    torch.testing.assert_close(ens(torch.as_tensor(X[:4])), ens(torch.as_tensor(rows)))  # fp64
    torch.testing.assert_close(ens(rows, members=[np.int64(1)]), ens(rows)[1:])
    for members in (1, [], [[0]]):
        with pytest.raises(ValueError, match="allowed: a non-empty list of integer member"):
            ens(rows, members=members)
    tensors = torch.as_tensor(X), torch.as_tensor(Y)
    np.testing.assert_allclose(ens.member_mse(X, Y).numpy(), ens.member_mse(*tensors).numpy())
    bf16 = torch.as_tensor(rows).bfloat16()  # real numbers, a dtype NumPy lacks
    assert ens.predict(bf16)[0].shape == (4, 2)
    for call, says in ((lambda: AnchoredEnsemble(3, 2, activation=["relu"]), "activation must"),
                       (lambda: AnchoredEnsemble(3, 2, noise_var=10**400), "noise_var = 1"),
                       (lambda: ens.unanchor(-1), "weight_decay = -1 is invalid"),
                       (lambda: ens.make_optimizer("x"), "lr = 'x' is invalid")):  # fmt: skip
        with pytest.raises(ValueError, match=says):
            call()
    with pytest.raises(NonFiniteError, match="training loss is no longer finite"):
        ens.fit(X, np.full((16, 2), 1e30), epochs=1, batch_size=8)  # squares overflow float32


def test_member_mse_refuses_a_broadcast_and_a_meta_device_is_refused_at_construction():
    """The sixth QA pass: Y of one column or one row was broadcast into a wrong error, chunk 0
    a raw range() error; device 'meta' constructed and then failed inside torch."""
    ens = AnchoredEnsemble(3, 2, hidden=(8,), ensemble_size=2,
                           generator=torch.Generator().manual_seed(0))  # fmt: skip
    X, Y = np.zeros((5, 3)), np.zeros((5, 2))
    for y in (Y[:, :1], Y[:1], Y[:4]):
        with pytest.raises(ValueError, match=r"member_mse takes X \[N, 3\] and Y \[N, 2\]"):
            ens.member_mse(X, y)
    with pytest.raises(ValueError, match="chunk = 0 is invalid"):
        ens.member_mse(X, Y, chunk=0)
    with pytest.raises(TypeError, match="keep_predictions must be True or False"):
        ens.member_mse(X, Y, keep_predictions="yes")
    with pytest.raises(ValueError, match="device = .*meta.* is not usable here"):
        AnchoredEnsemble(3, 2, hidden=(8,), device="meta")
