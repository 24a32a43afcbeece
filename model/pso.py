"""Particle swarm optimisation (Kennedy & Eberhart 1995, inertia weight of Shi & Eberhart 1998), as
Padmini & Shankar use it to tune the dehazing parameters on FADE.

The fitness takes all particles at once: one batched forward pass per iteration.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field

import torch


@dataclass
class SwarmResult:
    best: torch.Tensor  # (D,) the global best position
    best_value: float  # its fitness
    history: list[float] = field(default_factory=list)  # global best fitness after each iteration
    evaluations: int = 0


def particle_swarm(
    fitness: Callable[[torch.Tensor], torch.Tensor],
    lower: torch.Tensor,
    upper: torch.Tensor,
    particles: int = 20,
    iterations: int = 20,
    inertia: float = 0.5,
    c1: float = 2.0,
    c2: float = 2.0,
    seed: int = 0,
    on_iteration: Callable[[int, float], None] | None = None,
    seeds: torch.Tensor | None = None,
) -> SwarmResult:
    """Minimise `fitness` inside the box [lower, upper].

    v ← w·v + c1·r1·(p_best − x) + c2·r2·(g_best − x);  x ← clip(x + v, lower, upper), with r1, r2
    uniform in [0, 1] per particle and dimension. A particle that hits a wall stops there: the
    velocity component that pushed it out is zeroed. The first iteration evaluates the initial
    positions (velocities zero), so `iterations` × `particles` fitness values in all: uniform draws,
    except that the first particles start at `seeds` where given. Seeding the box's corners puts a
    particle on each edge from the start: uniform draws almost never land on a bound, and a
    minimum on one that the swarm's best does not lie near is otherwise missed.

    Args:
        fitness: (N, D) positions → (N,) values, evaluated in one call per iteration.
        lower, upper: (D,) bounds.
        particles, iterations: swarm size and number of evaluations rounds.
        inertia, c1, c2: w, and the cognitive and social acceleration coefficients.
        seed: seeds the generator, so a run is reproducible.
        on_iteration: called with (iteration, best value) after each round (progress display).
        seeds: (K, D) starting positions of the first K ≤ `particles` particles (clipped to the
            bounds); the others start at uniform draws, the same draws as without seeds.
    """
    if particles < 1 or iterations < 1:
        raise ValueError(f"particles and iterations must be at least 1, got {particles}, {iterations}")
    lower, upper = lower.to(torch.float64), upper.to(torch.float64)
    generator = torch.Generator().manual_seed(seed)
    dims = lower.numel()

    def uniform() -> torch.Tensor:
        return torch.rand(particles, dims, generator=generator, dtype=torch.float64)

    position = lower + uniform() * (upper - lower)
    if seeds is not None:
        seeds = seeds.to(torch.float64).reshape(-1, dims)
        if seeds.shape[0] > particles:
            raise ValueError(f"{seeds.shape[0]} seeds for {particles} particles")
        position[: seeds.shape[0]] = torch.minimum(torch.maximum(seeds, lower), upper)
    velocity = torch.zeros_like(position)
    values = _evaluate(fitness, position)
    personal, personal_values = position.clone(), values.clone()
    best_index = int(torch.argmin(personal_values))
    result = SwarmResult(
        personal[best_index].clone(), float(personal_values[best_index]), evaluations=particles
    )
    result.history.append(result.best_value)
    if on_iteration:
        on_iteration(1, result.best_value)
    for iteration in range(2, iterations + 1):
        velocity = (
            inertia * velocity
            + c1 * uniform() * (personal - position)
            + c2 * uniform() * (result.best.unsqueeze(0) - position)
        )
        moved = position + velocity
        position = torch.minimum(torch.maximum(moved, lower), upper)
        velocity = torch.where(moved == position, velocity, torch.zeros_like(velocity))
        values = _evaluate(fitness, position)
        result.evaluations += particles
        improved = values < personal_values
        personal[improved], personal_values[improved] = position[improved], values[improved]
        best_index = int(torch.argmin(personal_values))
        if personal_values[best_index] < result.best_value:
            result.best, result.best_value = personal[best_index].clone(), float(personal_values[best_index])
        result.history.append(result.best_value)
        if on_iteration:
            on_iteration(iteration, result.best_value)
    return result


def box_corners(lower: torch.Tensor, upper: torch.Tensor) -> torch.Tensor:
    """The 2^D corners of the box [lower, upper], (2^D, D) float64, the first dimension slowest."""
    pairs = [
        torch.stack([lo, hi]) for lo, hi in zip(lower.to(torch.float64), upper.to(torch.float64), strict=True)
    ]
    return torch.cartesian_prod(*pairs).reshape(-1, lower.numel())


def _evaluate(fitness: Callable[[torch.Tensor], torch.Tensor], position: torch.Tensor) -> torch.Tensor:
    with torch.no_grad():
        values = fitness(position).to(torch.float64).reshape(-1)
    if values.numel() != position.shape[0]:
        raise ValueError(f"fitness returned {values.numel()} values for {position.shape[0]} particles")
    # A non-finite fitness never becomes a best.
    return torch.nan_to_num(values, nan=float("inf"))
