"""P_robot from the whole-shape model: against brute-force Monte Carlo on the exact body,
the deterministic robot, the path's resolution, and the model's file round trip."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import trimesh

from tdcr_mdn.models.actuation import ActuationEnsemble
from tdcr_mdn.planning import Environment
from tdcr_mdn.planning.collider import BodyCollider
from tdcr_mdn.planning.risk import ERROR_DRAWS, ERROR_SAMPLES, RiskModel, colliding_samples
from tdcr_mdn.planning.risk_validation import body_clearance
from tdcr_mdn.planning.rollouts import dense_motion, densify_path, simulated_collision_rate
from tdcr_mdn.planning.validation import body_collisions, body_edges
from tdcr_mdn.robot import TendonRobot
from tests.helpers.risk import gaussian_actuation
from tests.helpers.robot_configs import robot_cfg

pytestmark = pytest.mark.usefixtures("one_thread")


@pytest.fixture(scope="module")
def near_contact(robot: TendonRobot, obstacle_env) -> np.ndarray:
    """A short straight motion whose nominal body passes ~2 mm from the sphere."""
    for pull in np.linspace(0.0, 0.03, 61):
        d = np.array([[pull, 0.0, 0.0, 0.0]])
        if body_clearance(robot, obstacle_env, d)[0] < 2.5e-3:
            return np.linspace(d[0] - [0.0, 4e-4, 0, 0], d[0] + [0.0, 4e-4, 0, 0], 5)
    raise AssertionError("no pull brings the body near the sphere")


def _exact_and_linearised(risk, env, path, n: int, seed: int) -> tuple[np.ndarray, np.ndarray]:
    """Sample by sample: the linearised body collided exactly (every vertex and edge, no
    pruning) and every sample's body solved exactly and collided, at every checked state."""
    robot = risk.robot
    states = densify_path(robot, path, max_body_step=1e-3)
    rng = np.random.default_rng(seed)
    offsets = risk.actuation.members[0].sample_offsets(
        states, rng.random(n), rng.standard_normal((n, 4))
    )
    linear = colliding_samples(risk.near_body(risk.linearised_body(states), env, 0.0), offsets)
    sol = robot.solve_displacements((states[None] + offsets).reshape(-1, 4), check_limits=False)
    vertices = np.asarray(robot.body_vertices(sol))
    collider = BodyCollider(robot.body_faces(), vertices[0])  # body_collisions' answer, faster
    exact = collider.collides(env, vertices).reshape(n, len(states)).any(axis=1)
    assert 0.1 < exact.mean() < 0.9, "the motion should be genuinely uncertain"
    return linear, exact


def _as_soup(env: Environment) -> Environment:
    """The same surface under the open-surface rule (the exact vertex-and-edge test)."""
    mesh = trimesh.Trimesh(env.vertices, env.faces, process=False)
    return Environment(mesh, free_space="soup")


def test_linearised_decisions_match_the_exact_bodies(robot, obstacle_env, near_contact) -> None:
    risk, n = RiskModel(gaussian_actuation(3e-4), robot), 120
    linear, exact = _exact_and_linearised(risk, obstacle_env, near_contact, n, seed=3)
    assert (linear != exact).mean() <= 0.05, (linear.mean(), exact.mean())  # tangent planes
    soup = _as_soup(obstacle_env)  # the same sphere, collided vertex and edge exactly
    linear, exact = _exact_and_linearised(risk, soup, near_contact, n, seed=3)
    assert (linear != exact).mean() <= 0.02, (linear.mean(), exact.mean())
    est = risk.collision_probability(near_contact, obstacle_env, n_samples=n, seed=3)
    assert est.p == linear.mean() and est.lower <= est.p <= est.upper and est.n == n


def test_a_thin_sheet_is_collided_as_the_exact_bodies_collide_it(robot) -> None:
    """A plate the body passes through near its free edge (an open surface, as the real
    meshes' membranes): the samples whose body pierces it collide, the others pass beside
    it. The body's vertices stay off the plate while its edges pierce it: the vertex-only
    tangent-plane model this replaced read 0.04 here against 0.6; the linearised body
    collided vertex and edge by edge agrees with the exact bodies sample by sample."""
    path = np.linspace([0.01, -4e-4, 0.0, 0.0], [0.01, 4e-4, 0.0, 0.0], 5)
    shape = np.asarray(robot.body_vertices(robot.solve_displacements(path[2:3])))[0]
    z = 0.8 * shape[:, 2].max()
    x, y = shape[np.abs(shape[:, 2] - z) < 2e-3, :2].mean(axis=0)
    x += 8e-3  # the plate's edge: beside the body's axis, within the samples' spread
    corners = [[x, y - 0.03, z], [x + 0.06, y - 0.03, z], [x + 0.06, y + 0.03, z], [x, y + 0.03, z]]
    plate = trimesh.Trimesh(np.array(corners), [[0, 1, 2], [0, 2, 3]], process=False)
    env = Environment.from_mesh(plate, free_space="soup", check_base=False, name="plate")
    risk, n = RiskModel(gaussian_actuation(3e-4), robot), 200
    linear, exact = _exact_and_linearised(risk, env, path, n, seed=3)
    assert (linear != exact).mean() <= 0.02, (linear.mean(), exact.mean())
    est = risk.collision_probability(path, env, n_samples=n, seed=3)
    assert est.lower <= exact.mean() <= est.upper, (est, exact.mean())


@pytest.mark.parametrize("rule", ["outside", "soup"])
def test_pruning_changes_no_sample(robot, obstacle_env, near_contact, rule: str) -> None:
    """The estimate asks the surface only about the near body (near_body with the
    samples' reach): per member, exactly the counts of colliding_samples on every vertex
    (and edge), on motions into, near and clear of the sphere, with and without clearance,
    under both modes (tangent planes for a closed surface, exact for an open one)."""
    members = [gaussian_actuation(3e-4), gaussian_actuation(3e-4, 1e-4, memory_width=1e-3)]
    risk, n = RiskModel(ActuationEnsemble(members), robot), 200
    if rule == "soup":
        obstacle_env = _as_soup(obstacle_env)
    pruned_some = partial_some = False
    for shift, clearance in ((0.0, 0.0), (0.0, 2e-3), (0.015, 0.0), (-0.01, 1e-3)):
        path = near_contact + np.array([shift, 0.0, 0.0, 0.0])
        states = densify_path(robot, path)
        body = risk.linearised_body(states)
        offsets = risk.sample_offsets(states, n, seed=5)
        reach = np.max([np.abs(o).max(axis=0) for o in offsets], axis=0)
        near = risk.near_body(body, obstacle_env, clearance, reach)
        every = risk.near_body(body, obstacle_env, clearance)
        assert len(every.state) == body.vertices.shape[0] * body.vertices.shape[1]
        full = [int(colliding_samples(every, o).sum()) for o in offsets]
        assert [int(colliding_samples(near, o).sum()) for o in offsets] == full
        est = risk.collision_probability(
            path, obstacle_env, clearance=clearance, n_samples=n, seed=5
        )
        assert est.members == tuple(k / n for k in full), (shift, clearance, full, est)
        pruned_some |= len(near.state) < len(every.state)
        partial_some |= 0 < min(full) < n
    assert pruned_some and partial_some, "the motions should be partly near the sphere"


def test_deterministic_model_agrees_with_the_deterministic_robot(
    robot, obstacle_env, near_contact
) -> None:
    risk = RiskModel(gaussian_actuation(1e-9), robot)  # no spread: the nominal body
    for shift, clearance in ((0.0, 0.0), (0.0, 3e-3), (-0.01, 0.0)):
        path = near_contact + np.array([shift, 0, 0, 0])
        est = risk.collision_probability(path, obstacle_env, clearance=clearance, n_samples=50)
        truth = simulated_collision_rate(
            robot, path, obstacle_env, None, clearance=clearance, seed=0
        )
        assert est.p == truth.p, (shift, clearance, est.p, truth.p)


def test_the_estimate_does_not_depend_on_the_waypoint_count(
    robot, obstacle_env, near_contact
) -> None:
    risk = RiskModel(gaussian_actuation(3e-4), robot)
    coarse = risk.collision_probability(near_contact[[0, -1]], obstacle_env, n_samples=500, seed=1)
    fine = np.linspace(near_contact[0], near_contact[-1], 40)
    dense = risk.collision_probability(fine, obstacle_env, n_samples=500, seed=1)
    assert abs(coarse.p - dense.p) < 0.03 and coarse.lower <= dense.upper


def test_load_save_and_bad_input(robot, tmp_path: Path, obstacle_env, monkeypatch) -> None:
    monkeypatch.chdir(tmp_path)  # a project where `make run` has not trained the model yet
    with pytest.raises(FileNotFoundError, match=r"risk model .* does not exist \(run `make run`"):
        RiskModel.load()
    file = gaussian_actuation(3e-4, robot_config=robot_cfg()).save(tmp_path / "a.pt")
    loaded = RiskModel.load(file)
    assert loaded.robot.n_tendons == 4 and loaded.source == str(file)
    with pytest.raises(ValueError, match=r"records no robot"):
        RiskModel.load(gaussian_actuation(3e-4).save(tmp_path / "b.pt"))
    with pytest.raises(ValueError, match=r"path: expected finite displacements \[W, T=4\]"):
        loaded.collision_probability(np.zeros((3, 2)), obstacle_env)


def test_the_dense_motions_nominal_shapes_are_reused(robot, near_contact) -> None:
    """``linearised_body`` on the shapes ``dense_motion`` solved equals a fresh solve (to the
    solver's tolerance), and a motion of other states is refused."""
    risk = RiskModel(gaussian_actuation(3e-4), robot)
    motion = dense_motion(robot, near_contact, 1e-3)
    fresh, reused = risk.linearised_body(motion.states), risk.linearised_body(motion.states, motion)
    assert fresh.converged.all() and reused.converged.all()
    np.testing.assert_allclose(reused.vertices, fresh.vertices, rtol=0, atol=1e-9)
    np.testing.assert_allclose(reused.jacobian, fresh.jacobian, rtol=0, atol=1e-3)
    assert np.abs(fresh.jacobian).max() > 0.1  # m per m: the tolerance is tight against it
    part = motion[1:]
    assert len(part.states) == len(motion.states) - 1 and part.nominal.batch_size == len(
        part.states
    )
    with pytest.raises(ValueError, match="nominal"):
        risk.linearised_body(motion.states[1:], motion)


@pytest.mark.parametrize("clearance", [0.0, 1.5e-3])
def test_exact_mode_is_the_linearised_bodies_collided_one_by_one(
    robot, obstacle_env, near_contact, clearance: float
) -> None:
    """Under an open surface, ``colliding_samples`` (its pruning included) decides as
    ``body_collisions`` does on every sample's linearised body ``vertex + J delta`` at every
    checked state: a brute-force reference without any bound."""
    soup = _as_soup(obstacle_env)
    risk, n = RiskModel(gaussian_actuation(6e-4), robot), 40
    for shift in (0.0, 0.01):
        states = densify_path(robot, near_contact + np.array([shift, 0.0, 0.0, 0.0]))
        body = risk.linearised_body(states)
        offsets = risk.sample_offsets(states, n, seed=2)[0]  # [S, W, T]
        moved = body.vertices[None] + np.einsum("wvkt,swt->swvk", body.jacobian, offsets)
        edges = body_edges(robot.body_faces())
        brute = body_collisions(soup, moved.reshape(-1, *moved.shape[2:]), edges, clearance)
        brute = brute.reshape(n, len(states)).any(axis=1)
        reach = np.abs(offsets).max(axis=0)
        ours = colliding_samples(risk.near_body(body, soup, clearance, reach), offsets)
        np.testing.assert_array_equal(ours, brute)
        assert shift != 0.0 or 0 < brute.sum() < n, "the motion should be partly colliding"


def test_the_interval_holds_the_models_error(robot, obstacle_env, near_contact) -> None:
    """With the error of the model's mean offsets (``model_error``) the interval spans the
    Clopper-Pearson limits of the same samples shifted by draws of that error; ``p`` does
    not change; zero error or ``model_error=False`` gives the members' interval. And it
    holds what it claims: for robots whose mean offset is off by draws of that error, the
    true rate (2000 fresh samples) lies above the upper limit no more often than a 97.5 %
    limit allows (binomial tail, 40 robots)."""
    member, error = gaussian_actuation(3e-4), np.diag([1.0, 0.6, 0.8, 0.4]) * (1.5e-4) ** 2
    plain = RiskModel(ActuationEnsemble([member]), robot)
    risk = RiskModel(ActuationEnsemble([member], model_error=error), robot)
    zero = RiskModel(ActuationEnsemble([member], model_error=np.zeros((4, 4))), robot)
    a = plain.collision_probability(near_contact, obstacle_env, n_samples=300, seed=2)
    b = risk.collision_probability(near_contact, obstacle_env, n_samples=300, seed=2)
    c = risk.collision_probability(
        near_contact, obstacle_env, n_samples=300, seed=2, model_error=False
    )
    assert a.p == b.p == c.p and (a.lower, a.upper) == (c.lower, c.upper)
    # zero error: every draw counts the members' first ERROR_SAMPLES samples unshifted
    n = ERROR_SAMPLES
    z = zero.collision_probability(near_contact, obstacle_env, n_samples=n, seed=2)
    a_n = plain.collision_probability(near_contact, obstacle_env, n_samples=n, seed=2)
    assert (z.p, z.lower, z.upper) == (a_n.p, a_n.lower, a_n.upper)
    assert b.lower < a.lower and b.upper > a.upper, (a, b)
    shifts = risk.error_shifts(2)
    assert shifts.shape == (ERROR_DRAWS, 4)
    np.testing.assert_allclose(
        np.cov(risk.error_shifts(5).T, bias=True), error, atol=0.7 * error.max()
    )
    # the true rates of robots whose mean is off by draws of the error
    states = densify_path(robot, near_contact)
    body = risk.linearised_body(states)
    offsets = risk.sample_offsets(states, 2000, seed=11)[0]
    truths = np.random.default_rng(3).multivariate_normal(np.zeros(4), error, 40)
    reach = np.abs(offsets).max(axis=0) + np.abs(truths).max(axis=0)
    near = risk.near_body(body, obstacle_env, 0.0, reach)
    rates = np.array([colliding_samples(near, offsets + t).mean() for t in truths])
    assert 0.05 < np.median(rates) < 0.95 and rates.std() > 0.05, rates
    estimates = [
        risk.collision_probability(near_contact, obstacle_env, n_samples=300, seed=s)
        for s in range(40)
    ]
    above = sum(r > e.upper for r, e in zip(rates, estimates, strict=True))
    below = sum(r < e.lower for r, e in zip(rates, estimates, strict=True))
    # without the model's error the interval would miss most of them
    assert sum(r > a.upper for r in rates) > 8 and sum(r < a.lower for r in rates) > 8
    assert above <= 4 and below <= 4, (above, below)  # P(X >= 5 | 40, 0.025) = 1.4 %
