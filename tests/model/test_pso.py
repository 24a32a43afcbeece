"""The particle swarm: finds minima, stays in bounds, one batched call per iteration, reproducible."""

from __future__ import annotations

import pytest

torch = pytest.importorskip("torch")

from fogsight.model.pso import particle_swarm  # noqa: E402

LOWER, UPPER = torch.tensor([0.0, 0.0, 0.0001]), torch.tensor([0.5, 0.99, 1.0])


def test_finds_an_interior_minimum_and_calls_once_per_iteration():
    target = torch.tensor([0.2, 0.7, 0.3], dtype=torch.float64)
    calls = []

    def sphere(x):
        calls.append(x.shape)
        return ((x - target) ** 2).sum(dim=1)

    result = particle_swarm(sphere, LOWER, UPPER, particles=20, iterations=40, seed=1)
    assert torch.allclose(result.best, target, atol=2e-2)
    assert len(calls) == 40 and all(shape == (20, 3) for shape in calls)
    assert result.evaluations == 800 and len(result.history) == 40
    assert all(a >= b for a, b in zip(result.history, result.history[1:], strict=False))


def test_minimum_on_a_wall_is_reached_and_positions_stay_inside():
    seen = []

    def downhill(x):
        seen.append(x.clone())
        return -x.sum(dim=1)  # best at the upper corner

    result = particle_swarm(downhill, LOWER, UPPER, particles=10, iterations=15, seed=0)
    positions = torch.cat(seen)
    assert (positions >= LOWER.double()).all() and (positions <= UPPER.double()).all()
    assert torch.allclose(result.best, UPPER.double(), atol=1e-3)


def test_same_seed_same_run_other_seed_other_run():
    def f(x):
        return (x**2).sum(dim=1) + torch.sin(20 * x).sum(dim=1)

    a = particle_swarm(f, LOWER, UPPER, seed=3, iterations=5)
    b = particle_swarm(f, LOWER, UPPER, seed=3, iterations=5)
    c = particle_swarm(f, LOWER, UPPER, seed=4, iterations=5)
    assert torch.equal(a.best, b.best) and a.history == b.history
    assert not torch.equal(a.best, c.best)


def test_nan_fitness_never_becomes_the_best():
    def f(x):
        values = x.sum(dim=1)
        values[0] = float("nan")
        return values

    result = particle_swarm(f, LOWER, UPPER, particles=5, iterations=3)
    assert torch.isfinite(torch.tensor(result.best_value))


def test_bad_sizes_are_refused():
    with pytest.raises(ValueError):
        particle_swarm(lambda x: x.sum(1), LOWER, UPPER, particles=0)


def test_seeds_start_the_first_particles_and_leave_the_other_draws_alone():
    first = []

    def record(x):
        if not first:
            first.append(x.clone())
        return x.sum(dim=1)

    particle_swarm(record, LOWER, UPPER, particles=6, iterations=1, seed=2)
    plain = first.pop()
    seeds = torch.tensor([[0.3, 0.95, 0.1], [-1.0, 2.0, 0.5]])  # the second one outside: clipped
    particle_swarm(record, LOWER, UPPER, particles=6, iterations=1, seed=2, seeds=seeds)
    seeded = first.pop()
    assert seeded[0].tolist() == pytest.approx([0.3, 0.95, 0.1])
    assert seeded[1].tolist() == pytest.approx([0.0, 0.99, 0.5])
    assert torch.equal(seeded[2:], plain[2:])
    with pytest.raises(ValueError, match="seeds"):
        particle_swarm(record, LOWER, UPPER, particles=1, iterations=1, seeds=seeds)


def test_a_corner_minimum_away_from_the_swarm_is_found_when_the_corners_are_seeded():
    from fogsight.model.pso import box_corners

    corner = torch.tensor([0.0, 0.99, 0.0001], dtype=torch.float64)

    def deceptive(x):
        # A broad basin inside the box, and a narrow deeper well at one corner that uniform draws miss.
        basin = ((x - torch.tensor([0.4, 0.5, 0.6], dtype=x.dtype)) ** 2).sum(dim=1)
        well = ((x - corner.to(x.dtype)) ** 2).sum(dim=1) < 1e-4
        return torch.where(well, -1.0 + ((x - corner) ** 2).sum(dim=1), basin)

    lower, upper = (torch.tensor(b, dtype=torch.float64) for b in ([0.0, 0.0, 0.0001], [0.5, 0.99, 1.0]))
    corners = box_corners(lower, upper)
    expected = [[a, b, c] for a in (0.0, 0.5) for b in (0.0, 0.99) for c in (0.0001, 1.0)]
    assert corners.tolist() == expected
    plain = particle_swarm(deceptive, LOWER, UPPER, particles=20, iterations=20, seed=0)
    seeded = particle_swarm(deceptive, LOWER, UPPER, particles=20, iterations=20, seed=0, seeds=corners)
    assert plain.best_value > 0  # the basin: the well is never sampled
    assert seeded.best_value == pytest.approx(-1.0) and torch.allclose(seeded.best, corner, atol=1e-7)
