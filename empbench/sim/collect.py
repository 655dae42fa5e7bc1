"""Experience collection: random-policy trajectories from random resets, stored compactly.

``collect(scene, n_trajectories, steps_per_trajectory, seed=0)`` runs a uniform random policy (actions uniform in
the declared bounds) from ``scene.sample_reset`` starts, all trajectories stepped together through
``scene.rollout`` (multi-threaded C). Each trajectory step is stored once: the raw state, and (with
``pixels=True``) the rendered observation as uint8, exactly as :class:`~empbench.sim.envs.PixelRenderer` renders it.
Optional Gaussian *process noise* (``process_noise``, a standard deviation in the normalised state space) is added
to the state after every control step, so that the data carry real stochasticity.

Training tuples (S_t, a_t .. a_{t+k-1}, S_{t+k}) are never materialised: :meth:`Dataset.windows` returns a
:class:`Windows` whose arrays are strided *views* into the trajectory buffers, and :meth:`Windows.sample`
gathers one batch of tuples as torch tensors.

``start_sets(scene, rng, n_starts, per_start)`` samples the other kind of experience: many k-step sequences from
*one* start. Each start comes from ``scene.sample_reset``; from it ``per_start`` sequences uniform in the declared
action box are executed (``scene.rollout``) and the declared channel noise (``noise_std`` on the scaled end
state) is added to each end point, as the reference adds it. Contrastive estimators need such sets: the other
sequences from the same start are the negatives of a bound on I(a; s' | s).
"""

from __future__ import annotations

import dataclasses
from typing import Any

import numpy as np
from numpy.lib.stride_tricks import sliding_window_view

from empbench.contract.estimator import FitContext
from empbench.contract.scene import Scene
from empbench.contract.spec import Box

__all__ = ["Dataset", "StartSets", "Windows", "collect", "start_sets"]


@dataclasses.dataclass
class Dataset:
    """Trajectories of one scene. ``states`` (n, T+1, d) raw; ``actions`` (n, T, nu); ``frames`` (n, T+1, H, W, C)
    uint8 or None when collected without pixels. ``transitions`` = n * T env steps."""

    scene_name: str
    states: np.ndarray
    actions: np.ndarray
    frames: np.ndarray | None
    seed: int
    process_noise: float = 0.0
    dropped_unstable: int = 0  # trajectories dropped because the simulator went unstable on them

    @property
    def n_trajectories(self) -> int:
        return int(self.states.shape[0])

    @property
    def steps_per_trajectory(self) -> int:
        return int(self.actions.shape[1])

    @property
    def transitions(self) -> int:
        return self.n_trajectories * self.steps_per_trajectory

    @property
    def nbytes(self) -> int:
        return int(self.states.nbytes + self.actions.nbytes + (0 if self.frames is None else self.frames.nbytes))

    def windows(self, k: int, trajectories: np.ndarray | slice | None = None) -> Windows:
        """All k-step windows (as views) of the given trajectories (default all; a slice keeps them views)."""
        k = int(k)
        if not 1 <= k <= self.steps_per_trajectory:
            raise ValueError(f"k must be in [1, {self.steps_per_trajectory}] (the trajectory length); got {k}")
        sel = slice(None) if trajectories is None else trajectories
        if not isinstance(sel, slice):
            raise TypeError("trajectories must be a slice (fancy indexing would copy the frames)")
        n_t = self.steps_per_trajectory + 1 - k  # window starts per trajectory
        states, actions = self.states[sel], self.actions[sel]
        # (n, T-k+1, k, nu) view: sliding_window_view puts the window axis last, move it next to time
        act = np.moveaxis(sliding_window_view(actions, k, axis=1), -1, 2)[:, :n_t]
        frames = self.frames[sel] if self.frames is not None else None
        return Windows(
            k=k,
            states_t=states[:, :n_t],
            states_tk=states[:, k:],
            actions=act,
            frames_t=None if frames is None else frames[:, :n_t],
            frames_tk=None if frames is None else frames[:, k:],
        )


@dataclasses.dataclass
class Windows:
    """k-step training tuples as views: index (trajectory i, start t) gives S_t = frames_t[i, t],
    a = actions[i, t] (k, nu), S_{t+k} = frames_tk[i, t] (and the raw states_t / states_tk)."""

    k: int
    states_t: np.ndarray
    states_tk: np.ndarray
    actions: np.ndarray
    frames_t: np.ndarray | None
    frames_tk: np.ndarray | None

    def __len__(self) -> int:
        return int(self.states_t.shape[0] * self.states_t.shape[1])

    @property
    def shape(self) -> tuple[int, int]:
        return (self.states_t.shape[0], self.states_t.shape[1])

    def index(self, flat: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Flat window indices -> (trajectory, start) index arrays."""
        return np.divmod(np.asarray(flat, dtype=np.int64), self.states_t.shape[1])

    def gather(self, flat: np.ndarray, *, device: Any = "cpu", pixels: bool = True) -> dict[str, Any]:
        """One batch of tuples (copies only the batch) as torch tensors: ``actions`` (B, k*nu) float32,
        ``states_t``/``states_tk`` (B, d) float64 raw, and with pixels ``frames_t``/``frames_tk`` (B, H, W, C) uint8."""
        import torch

        i, t = self.index(flat)
        out: dict[str, Any] = {
            "actions": torch.from_numpy(np.ascontiguousarray(self.actions[i, t]).reshape(len(i), -1)
                                        .astype(np.float32)).to(device),
            "states_t": torch.from_numpy(np.ascontiguousarray(self.states_t[i, t])).to(device),
            "states_tk": torch.from_numpy(np.ascontiguousarray(self.states_tk[i, t])).to(device),
        }
        if pixels and self.frames_t is not None and self.frames_tk is not None:
            out["frames_t"] = torch.from_numpy(self.frames_t[i, t]).to(device)
            out["frames_tk"] = torch.from_numpy(self.frames_tk[i, t]).to(device)
        return out

    def sample(self, rng: np.random.Generator, batch_size: int, **kwargs: Any) -> dict[str, Any]:
        """A uniformly random batch of tuples (with replacement), drawn from ``rng``."""
        return self.gather(rng.integers(0, len(self), size=batch_size), **kwargs)


def collect(scene: Scene, n_trajectories: int, steps_per_trajectory: int, *, seed: int = 0, pixels: bool = True,
            progress: bool = True, process_noise: float = 0.0, render_size: int | None = None,
            reset: Box | None = None, render_workers: int = 1) -> Dataset:
    """Collect ``n_trajectories`` random-policy trajectories of ``steps_per_trajectory`` control steps each, from
    starts uniform in the scene's reset box (or in ``reset``, raw state units).

    Seeded: the same (scene, sizes, seed, process_noise) gives identical states, actions and frames.
    ``process_noise`` is a standard deviation in the normalised state space (raw noise = it * state_scale),
    added after every control step. With ``pixels``, ``render_workers`` threads render contiguous shares of the
    trajectories, each with its own renderer (MuJoCo draws without the GIL, and each frame depends only on its
    state, so the frames are the same for any number of workers). Renderers are closed before returning.
    """
    from tqdm.auto import tqdm

    n, T = int(n_trajectories), int(steps_per_trajectory)
    if n < 1 or T < 1:
        raise ValueError(f"need at least one trajectory of at least one step; got {n} x {T}")
    if isinstance(render_workers, bool) or not isinstance(render_workers, int) or render_workers < 1:
        raise ValueError(f"render_workers must be a whole number of threads >= 1; got {render_workers!r}")
    if process_noise < 0 or not np.isfinite(process_noise):
        raise ValueError(f"process_noise must be a finite standard deviation >= 0; got {process_noise}")
    rng = np.random.default_rng(seed)
    spec = scene.spec
    d, nu = scene.state_dim, scene.nu
    states = np.empty((n, T + 1, d))
    if reset is not None and (reset.low.shape != (d,) or reset.high.shape != (d,) or np.any(reset.low > reset.high)):
        raise ValueError(f"reset must be a box of {d} components with low <= high; got {reset}")
    states[:, 0] = scene.sample_reset(rng, n, reset)
    actions = rng.uniform(spec.action_low, spec.action_high, size=(n, T, nu))
    noise = rng.standard_normal((n, T, d)) * (process_noise * spec.state_scale) if process_noise > 0 else None

    frames = None
    with tqdm(total=n * T, desc=f"collect {scene.name}", unit="step", disable=not progress, leave=False) as bar:
        alive = np.ones(n, dtype=bool)  # trajectories on which the simulator stayed stable
        for t in range(T):  # all trajectories advance together, one control step at a time
            nxt = np.full((n, d), np.nan)
            nxt[alive] = scene.rollout(states[alive, t], actions[alive, t:t + 1])
            if noise is not None:
                nxt = nxt + noise[:, t]
            states[:, t + 1] = nxt
            alive &= np.all(np.isfinite(nxt), axis=1)
            if not alive.any():
                raise RuntimeError(f"{scene.name}: the simulator went unstable on every trajectory by step "
                                   f"{t + 1}; check the scene's timestep, gains and contacts")
            bar.update(n)
        if not alive.all():  # an unstable rollout is never data: drop those trajectories, and say so
            states, actions = states[alive], actions[alive]
        if pixels:
            bar.reset(total=len(states))
            bar.set_description(f"render {scene.name}")
            frames = _render_trajectories(scene, states, render_size, render_workers, bar.update)
    return Dataset(scene_name=scene.name, states=states, actions=actions, frames=frames, seed=int(seed),
                   process_noise=float(process_noise), dropped_unstable=int(n - len(states)))


def data_key(scene: Scene, n_trajectories: int, steps_per_trajectory: int, *, seed: int, pixels: bool,
             process_noise: float = 0.0) -> str:
    """What names a :func:`collect` data set: the scene's content and channel, the sizes, the seed and the noise."""
    return (f"trajectories:{scene.content_hash}:{int(n_trajectories)}x{int(steps_per_trajectory)}:seed{int(seed)}:"
            f"{'pixels' if pixels else 'states'}:noise{float(process_noise)!r}")


def collect_shared(context: FitContext, n_trajectories: int, steps_per_trajectory: int, *, pixels: bool,
                   seed: int | None = None, process_noise: float = 0.0, render_workers: int = 1) -> Dataset:
    """:func:`collect` on ``context.scene`` with ``seed`` (default ``context.seed``), once per fit: an estimator and
    the encoders it fits in the same run that ask for the same data set get the same one (kept in
    ``context.shared``), counted once in the run's transitions (its :func:`data_key` is the source)."""
    scene = context.scene
    seed = context.seed if seed is None else int(seed)
    key = data_key(scene, n_trajectories, steps_per_trajectory, seed=seed, pixels=pixels,
                   process_noise=process_noise)
    data = context.shared.get(key)
    if data is None:
        data = collect(scene, n_trajectories, steps_per_trajectory, seed=seed, pixels=pixels,
                       progress=context.progress, process_noise=process_noise, render_workers=render_workers)
        context.shared[key] = data
    context.count_transitions(data.transitions, source=key)
    return data


def _render_trajectories(scene: Scene, states: np.ndarray, size: int | None, workers: int,
                         done: Any) -> np.ndarray:
    """(n, T+1, d) raw states -> (n, T+1, H, W, C) uint8 frames, trajectory by trajectory, on ``workers`` threads
    that each render a contiguous share with a renderer of their own; ``done(1)`` after each trajectory."""
    from concurrent.futures import ThreadPoolExecutor

    from empbench.sim.envs import IMAGE_SIZE, PixelRenderer

    size = size or IMAGE_SIZE
    shares = np.array_split(np.arange(len(states)), min(workers, len(states)))  # none empty: collect keeps >= 1
    with PixelRenderer(scene, size=size) as first:  # made here, so a missing GL backend fails before any thread
        frames = np.empty((len(states), states.shape[1]) + first.shape, dtype=np.uint8)

        def render_share(share: np.ndarray, renderer: PixelRenderer) -> None:
            for i in share:
                frames[i] = renderer.render(states[i])
                done(1)

        if len(shares) == 1:
            render_share(shares[0], first)
            return frames

        def own_renderer(share: np.ndarray) -> None:
            with PixelRenderer(scene, size=size) as renderer:
                render_share(share, renderer)

        with ThreadPoolExecutor(max_workers=len(shares) - 1) as pool:
            pending = [pool.submit(own_renderer, share) for share in shares[1:]]
            render_share(shares[0], first)
            for job in pending:
                job.result()  # a worker's error surfaces here
    return frames


@dataclasses.dataclass
class StartSets:
    """``per_start`` k-step sequences from each of ``n`` starts: ``starts`` (n, d) raw, ``actions`` (n, K, k, nu),
    ``ends`` (n, K, d) raw noisy end states (angles unwrapped). ``transitions`` = n * K * k control steps executed
    (including those of any set dropped because the simulator went unstable on it)."""

    starts: np.ndarray
    actions: np.ndarray
    ends: np.ndarray
    transitions: int
    dropped_unstable: int = 0

    def __len__(self) -> int:
        return int(self.starts.shape[0])


def start_sets(scene: Scene, rng: np.random.Generator, n_starts: int, per_start: int) -> StartSets:
    """``n_starts`` reset-distribution starts, each with ``per_start`` uniform action sequences rolled out through
    the scene's declared channel (see the module docstring). Deterministic given ``rng``'s state. A set in which
    any rollout went unstable is dropped whole (and counted), never returned as data."""
    n, K = int(n_starts), int(per_start)
    if n < 1 or K < 2:
        raise ValueError(f"need at least one start and two sequences per start; got {n} x {K}")
    spec = scene.spec
    k, nu, d = scene.horizon, scene.nu, scene.state_dim
    starts = scene.sample_reset(rng, n)
    actions = rng.uniform(spec.action_low, spec.action_high, size=(n, K, k, nu))
    final = scene.rollout(np.repeat(starts, K, axis=0), actions.reshape(n * K, k, nu)).reshape(n, K, d)
    noisy = final + rng.standard_normal(final.shape) * (spec.noise_std * spec.state_scale)
    ok = np.all(np.isfinite(noisy.reshape(n, -1)), axis=1)
    return StartSets(starts=starts[ok], actions=actions[ok], ends=noisy[ok], transitions=n * K * k,
                     dropped_unstable=int(n - ok.sum()))
