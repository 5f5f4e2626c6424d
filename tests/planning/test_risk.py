"""P_robot from the whole-shape model: against brute-force Monte Carlo on the exact body,
the deterministic robot, the path's resolution, and the model's file round trip."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from tdcr_mdn.models.actuation import ActuationEnsemble
from tdcr_mdn.planning.risk import RiskModel, colliding_samples
from tdcr_mdn.planning.risk_validation import body_clearance
from tdcr_mdn.planning.rollouts import BodyCollider, densify_path, simulated_collision_rate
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


def test_linearised_decisions_match_the_exact_bodies(robot, obstacle_env, near_contact) -> None:
    """Sample by sample: the linearised test against every sample's body solved exactly
    and collided at every checked state."""
    model, n = gaussian_actuation(3e-4), 120
    risk = RiskModel(model, robot)
    states = densify_path(robot, near_contact, max_body_step=1e-3)
    rng = np.random.default_rng(3)
    offsets = model.sample_offsets(states, rng.random(n), rng.standard_normal((n, 4)))
    b, a = risk.margins(risk.linearised_body(states), obstacle_env, 0.0)
    linear = colliding_samples(b, a, offsets)
    sol = robot.solve_displacements((states[None] + offsets).reshape(-1, 4), check_limits=False)
    vertices = np.asarray(robot.body_vertices(sol))
    collider = BodyCollider(robot.body_faces(), vertices[0])  # body_collisions' answer, faster
    exact = collider.collides(obstacle_env, vertices).reshape(n, len(states)).any(axis=1)
    assert 0.1 < exact.mean() < 0.9, "the motion should be genuinely uncertain"
    assert (linear != exact).mean() <= 0.05, (linear.mean(), exact.mean())
    est = risk.collision_probability(near_contact, obstacle_env, n_samples=n, seed=3)
    assert est.p == linear.mean() and est.lower <= est.p <= est.upper and est.n == n


def test_pruning_changes_no_sample(robot, obstacle_env, near_contact) -> None:
    """The estimate asks the surface only about vertices near it (near_vertices): per
    member, exactly the counts of colliding_samples on every vertex's margins, on motions
    into, near and clear of the sphere, with and without clearance."""
    members = [gaussian_actuation(3e-4), gaussian_actuation(3e-4, 1e-4, memory_width=1e-3)]
    risk, n = RiskModel(ActuationEnsemble(members), robot), 200
    near_some = inside_some = False
    for shift, clearance in ((0.0, 0.0), (0.0, 2e-3), (0.015, 0.0), (-0.01, 1e-3)):
        path = near_contact + np.array([shift, 0.0, 0.0, 0.0])
        states = densify_path(robot, path)
        body = risk.linearised_body(states)
        offsets = risk.sample_offsets(states, n, seed=5)
        reach = np.max([np.abs(o).max(axis=0) for o in offsets], axis=0)
        near = risk.near_vertices(body, obstacle_env, clearance, reach)
        b, a = risk.margins(body, obstacle_env, clearance)
        pruned_b, pruned_a = risk.pruned_margins(body, obstacle_env, clearance, reach)
        assert np.array_equal(pruned_b[near], b[near]) and np.array_equal(pruned_a[near], a[near])
        worst = (np.abs(a) * reach[:, None, :]).sum(-1)  # what colliding_samples skips
        assert (b[~near] > worst[~near]).all()
        full = [int(colliding_samples(b, a, o).sum()) for o in offsets]
        est = risk.collision_probability(
            path, obstacle_env, clearance=clearance, n_samples=n, seed=5
        )
        assert est.members == tuple(k / n for k in full), (shift, clearance, full, est)
        near_some |= 0 < near.mean() < 1
        inside_some |= bool((b[near] < 0).any()) and 0 < min(full) < n
    assert near_some and inside_some, "the motions should be partly near the sphere"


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
