"""Growing When Required (GWR) network: a self-organising topological map.

Implements the GWR of Marsland, Shapiro & Nehmzow (2002) as used for the PC-GWR and HD-GWR
maps of Zhou et al. (Sensors 2019), Section 3.3, steps 1-9:

1. start with two nodes, copies of two distinct random samples (seeded ``torch.Generator``);
2. take an input ``x`` (a place/HD-cell activity vector);
3. find the best (``b``, the paper's ``s``) and second-best (``t``) node by Euclidean distance;
4. create the edge ``b-t`` or reset its age to 0; compute the winner's activity ``a``;
5. if ``a < a_T`` and the winner's firing counter ``h_b < h_T``, insert ``r`` with
   ``w_r = (w_b + x) / 2`` and replace the edge ``b-t`` by ``b-r`` and ``r-t``; otherwise move the
   winner by ``eps_b * h_b * (x - w_b)`` and each neighbour ``i`` by ``eps_n * h_i * (x - w_i)``;
6. age every edge with an end at ``b`` by 1;
7. habituate the firing counters of ``b`` and of its neighbours (see *Habituation*);
8. delete edges older than ``a_max`` and nodes left without edges;
9. repeat until the stopping criterion holds (see *Stopping*).

A node inserted at step 5 is a neighbour of ``b`` at steps 6-7. As in the original, edges age
only at the winner, so a node that never wins but is often second-best keeps its edges.

Activity and ``a_T`` (step 4). ``activity`` selects how a distance ``d = ||x - w_b||`` becomes an
activity in (0, 1]:

* ``"paper"`` (default): ``a = exp(-d / (2 delta^2))``, the paper's formula;
* ``"gaussian"``: ``a = exp(-d^2 / (2 delta^2))``, a Gaussian tuning curve;
* ``"marsland"``: ``a = exp(-d)``, Marsland et al.'s original (``"paper"`` with delta^2 = 1/2).

Every variant is a decreasing function of ``d``, so ``a < a_T`` is the same test as
``d > insertion_radius``: ``2 delta^2 ln(1/a_T)`` (paper), ``delta sqrt(2 ln(1/a_T))``
(gaussian), ``ln(1/a_T)`` (marsland). Only the radius matters for the map; ``a_T`` and ``delta``
trade off, and scaling the data by ``c`` is undone by scaling the radius by ``c`` (for the paper's
formula: ``delta^2`` by ``c``). Hence a published ``a_T`` is meaningless without its distance
scale, and :meth:`GWR.fit_to_size` searches the radius (equivalently ``a_T``) for a map size.

Habituation (step 7). The paper's counter ``h(t) = h_0 - S/alpha (1 - exp(-alpha t / tau))`` is the
solution of ``tau dh/dt = alpha (h_0 - h) - S`` with ``h(0) = h_0``; it decays to the fixed point
``h* = h_0 - S/alpha``. Each time a node fires (as winner, or as a neighbour of the winner) its
clock advances by one step. ``tau_b`` and ``tau_n`` are used as *rates* (the reciprocal of the
paper's time constant), the convention of the values ``tau_b = 0.3``, ``tau_n = 0.1`` that public
codes use: with them the winner habituates faster than its neighbours, as intended.

* ``"closed_form"`` (default): the exact solution over one step,
  ``h <- h* + (h - h*) exp(-alpha tau)``. After ``n_b`` wins and ``n_n`` neighbour firings a node
  has ``h = h* + (h_0 - h*) exp(-alpha (tau_b n_b + tau_n n_n))``: the paper's formula with
  ``t / tau`` read as ``tau_b n_b + tau_n n_n``.
* ``"euler"``: the incremental update common in public codes,
  ``h <- h + tau (alpha (h_0 - h) - S)`` (one Euler step; needs ``alpha tau <= 1``).

Stopping (step 9). At most ``max_epochs`` passes over the data; stop earlier after an epoch that
inserted no node and changed the quantisation error (mean distance of the data to its best node)
by at most ``tol`` relative to the previous epoch. At ``max_nodes`` insertion is skipped (the
winner adapts instead).

Graph storage. During fitting, weights, firing counters and an ``int64`` age matrix (``-1`` = no
edge) are preallocated for ``max_nodes`` nodes (:mod:`navhrl.modules.gwr_steps` grows them, one
pass of steps 2-8 at a time). After :meth:`fit` the map is frozen in registered buffers
(``weights``, ``adjacency``, ``ages``, ``firing``, ``node_count``, ``fitted``); the constants
travel in the state dict's extra state, so
``GWR().load_state_dict(sd)`` restores the same map.
"""

from __future__ import annotations

import math
from typing import Any, Literal

import torch
from torch import Tensor, nn

from navhrl.modules.gwr_data import as_data, check, check_finite
from navhrl.modules.gwr_steps import NO_EDGE, grow

__all__ = ["GWR"]

Activity = Literal["paper", "gaussian", "marsland"]
Habituation = Literal["closed_form", "euler"]

_CHUNK = 8192  # rows per distance block in batched lookups


class GWR(nn.Module):
    """Growing When Required network (Marsland et al. 2002; Zhou et al. 2019, Section 3.3).

    ``gwr(x)`` maps inputs ``[..., D]`` to the index of their best-matching node (``int64``,
    ``[...]``); ``gwr(x, return_activities=True)`` also returns the activities of all nodes
    (``[..., n_nodes]``). See the module docstring for the variants and the storage layout.

    Args:
        a_T: activity threshold of step 5. 0.35 is the common public default for
            ``exp(-d)``; with the default ``delta`` (``"paper"`` = ``exp(-d)``) it inserts a node
            when an input is more than ``ln(1/0.35) = 1.05`` away from its best node. Data-scale
            dependent: use :meth:`fit_to_size` to get a map of a given size.
        h_T: firing threshold of step 5 (0.1, the value public codes use): with the defaults a
            node must win about 10 times (fewer if it also fires as a neighbour) before it may
            spawn a new node.
        eps_b: winner learning rate (0.1, lower end of public codes, for stable maps).
        eps_n: neighbour learning rate (0.01; the paper requires ``0 < eps_n < eps_b < 1``).
        tau_b: winner habituation rate (0.3, as in public codes).
        tau_n: neighbour habituation rate (0.1, as in public codes).
        alpha: habituation constant (1.05, as in public codes; ``alpha_b = alpha_n``).
        h_0: initial firing counter (1.0).
        S: stimulus strength (1.0); the counters decay towards ``h_0 - S/alpha`` (0.048), which
            must lie below ``h_T`` or no node is ever inserted.
        a_max: maximum edge age (100, lower end of public codes: data sets here hold a few
            thousand samples per epoch, and stale edges should vanish within one epoch).
        max_nodes: size cap and preallocated capacity (500, far above the 6-30 node maps of the
            paper, small enough that the ``max_nodes^2`` age matrix stays at 2 MB).
        max_epochs: maximum passes over the data (10, an upper bound; ``tol`` may stop earlier).
        tol: relative change of the quantisation error below which a growth-free epoch stops
            training (1e-3).
        activity: ``"paper"``, ``"gaussian"`` or ``"marsland"`` (see module docstring).
        delta: width ``delta`` of the ``"paper"``/``"gaussian"`` activity. ``sqrt(1/2)`` makes
            the paper's formula equal Marsland's ``exp(-d)`` so public ``a_T`` values carry over.
        habituation: ``"closed_form"`` (exact ODE step) or ``"euler"`` (Marsland's code).
        shuffle: visit the samples of each epoch in a random order (True: a trajectory's
            consecutive samples are strongly correlated, which makes online growth erratic).
        seed: seed of the generator used for the two initial nodes and the epoch orders.

    Attributes:
        history: per-epoch ``{"epoch", "n_nodes", "inserted", "removed", "qe"}`` of the last fit.
        search: trials ``(n_nodes, a_T, seed)`` of :meth:`fit_to_size` (empty otherwise).
    """

    weights: Tensor
    adjacency: Tensor
    ages: Tensor
    firing: Tensor
    node_count: Tensor
    fitted: Tensor

    _CONFIG_KEYS = (
        "a_T",
        "h_T",
        "eps_b",
        "eps_n",
        "tau_b",
        "tau_n",
        "alpha",
        "h_0",
        "S",
        "a_max",
        "max_nodes",
        "max_epochs",
        "tol",
        "activity",
        "delta",
        "habituation",
        "shuffle",
        "seed",
    )

    def __init__(
        self,
        a_T: float = 0.35,
        h_T: float = 0.1,
        eps_b: float = 0.1,
        eps_n: float = 0.01,
        tau_b: float = 0.3,
        tau_n: float = 0.1,
        alpha: float = 1.05,
        h_0: float = 1.0,
        S: float = 1.0,
        a_max: int = 100,
        max_nodes: int = 500,
        max_epochs: int = 10,
        tol: float = 1e-3,
        activity: Activity = "paper",
        delta: float = math.sqrt(0.5),
        habituation: Habituation = "closed_form",
        shuffle: bool = True,
        seed: int = 0,
    ) -> None:
        super().__init__()
        self._set_config(dict(locals()))
        self.register_buffer("weights", torch.zeros(0, 0))
        self.register_buffer("adjacency", torch.zeros(0, 0, dtype=torch.bool))
        self.register_buffer("ages", torch.zeros(0, 0, dtype=torch.int64))
        self.register_buffer("firing", torch.zeros(0))
        self.register_buffer("node_count", torch.zeros((), dtype=torch.int64))
        self.register_buffer("fitted", torch.zeros((), dtype=torch.bool))
        self.history: list[dict[str, float]] = []
        self.search: list[tuple[int, float, int]] = []

    # ------------------------------------------------------------------ configuration
    def _set_config(self, cfg: dict[str, Any]) -> None:
        c = {k: cfg[k] for k in self._CONFIG_KEYS}
        for key in ("activity", "habituation"):  # a config's StrEnum member: its plain string
            if isinstance(c[key], str):
                c[key] = str(c[key])
        check(0.0 < c["a_T"] < 1.0, f"a_T must lie in (0, 1), got {c['a_T']}")
        check(c["h_T"] > 0.0, f"h_T must be > 0, got {c['h_T']}")
        check(
            0.0 <= c["eps_n"] <= c["eps_b"] <= 1.0,
            f"need 0 <= eps_n <= eps_b <= 1, got eps_n={c['eps_n']}, eps_b={c['eps_b']}",
        )
        for key in ("tau_b", "tau_n", "alpha", "S", "delta"):
            check(c[key] > 0.0, f"{key} must be > 0, got {c[key]}")
        check(int(c["a_max"]) >= 1, f"a_max must be >= 1, got {c['a_max']}")
        check(int(c["max_nodes"]) >= 2, f"max_nodes must be >= 2, got {c['max_nodes']}")
        check(int(c["max_epochs"]) >= 1, f"max_epochs must be >= 1, got {c['max_epochs']}")
        check(c["tol"] >= 0.0, f"tol must be >= 0, got {c['tol']}")
        check(
            c["activity"] in ("paper", "gaussian", "marsland"),
            f"activity must be 'paper', 'gaussian' or 'marsland', got {c['activity']!r}",
        )
        check(
            c["habituation"] in ("closed_form", "euler"),
            f"habituation must be 'closed_form' or 'euler', got {c['habituation']!r}",
        )
        h_star = c["h_0"] - c["S"] / c["alpha"]
        check(
            h_star < c["h_T"],
            f"firing counters settle at h_0 - S/alpha = {h_star:.4g}, which is not below "
            f"h_T = {c['h_T']}: no node could ever be inserted",
        )
        if c["habituation"] == "euler":
            for key in ("tau_b", "tau_n"):
                check(
                    c["alpha"] * c[key] <= 1.0,
                    f"euler habituation needs alpha * {key} <= 1, got {c['alpha'] * c[key]:.4g}",
                )
        for key in ("a_max", "max_nodes", "max_epochs", "seed"):
            c[key] = int(c[key])
        for key in ("a_T", "h_T", "eps_b", "eps_n", "tau_b", "tau_n", "alpha", "h_0", "S"):
            c[key] = float(c[key])
        c["delta"], c["tol"], c["shuffle"] = float(c["delta"]), float(c["tol"]), bool(c["shuffle"])
        for key, value in c.items():
            setattr(self, key, value)

    def config(self) -> dict[str, Any]:
        """The constructor arguments of this map (``GWR(**gwr.config())`` is an unfitted copy)."""
        return {k: getattr(self, k) for k in self._CONFIG_KEYS}

    def get_extra_state(self) -> dict[str, Any]:
        return self.config()

    def set_extra_state(self, state: dict[str, Any]) -> None:
        self._set_config({**self.config(), **state})

    def _load_from_state_dict(self, state_dict, prefix, *args, **kwargs) -> None:
        # Buffers of a fitted map have data-dependent shapes: resize ours before copying.
        for name, buf in self._buffers.items():
            incoming = state_dict.get(prefix + name)
            if buf is not None and incoming is not None and incoming.shape != buf.shape:
                self._buffers[name] = buf.new_empty(incoming.shape, dtype=incoming.dtype)
        super()._load_from_state_dict(state_dict, prefix, *args, **kwargs)

    # ------------------------------------------------------------------ activity
    def activity_at(self, d: Tensor | float) -> Tensor | float:
        """The activity of a node at distance ``d`` from the input (step 4; see *Activity*)."""
        exp = torch.exp if isinstance(d, Tensor) else math.exp
        if self.activity == "paper":
            return exp(-d / (2.0 * self.delta**2))
        if self.activity == "gaussian":
            return exp(-(d * d) / (2.0 * self.delta**2))
        return exp(-d)

    @property
    def insertion_radius(self) -> float:
        """Distance beyond which the winner's activity falls below ``a_T`` (step 5)."""
        log_inv = -math.log(self.a_T)
        if self.activity == "paper":
            return 2.0 * self.delta**2 * log_inv
        if self.activity == "gaussian":
            return self.delta * math.sqrt(2.0 * log_inv)
        return log_inv

    def _habituation_factors(self) -> tuple[float, float, float]:
        """Fixed point ``h*`` and the per-firing factors on ``h - h*`` (winner, neighbour)."""
        h_star = self.h_0 - self.S / self.alpha
        if self.habituation == "closed_form":
            return h_star, math.exp(-self.alpha * self.tau_b), math.exp(-self.alpha * self.tau_n)
        return h_star, 1.0 - self.alpha * self.tau_b, 1.0 - self.alpha * self.tau_n

    # ------------------------------------------------------------------ public state
    @property
    def is_fitted(self) -> bool:
        return bool(self.fitted)

    @property
    def n_nodes(self) -> int:
        return int(self.node_count)

    @property
    def dim(self) -> int:
        """Input dimension of the fitted map (0 before fitting)."""
        return self.weights.shape[1]

    @property
    def edges(self) -> Tensor:
        """Edges as an ``[E, 2]`` ``int64`` tensor with ``i < j``, sorted."""
        return torch.triu(self.adjacency, diagonal=1).nonzero()

    def extra_repr(self) -> str:
        state = f"n_nodes={self.n_nodes}, dim={self.dim}" if self.is_fitted else "unfitted"
        return f"{state}, a_T={self.a_T:.4g}, activity={self.activity!r}"

    # ------------------------------------------------------------------ fitting
    def fit(self, data: Tensor) -> GWR:
        """Grow the map on ``data`` (``[N, D]``, N >= 2) and freeze it. Returns ``self``."""
        if self.is_fitted:
            raise RuntimeError(
                f"this GWR is already fitted ({self.n_nodes} nodes) and frozen; "
                "call refit(data) to discard it and grow a new map"
            )
        x = as_data(data).detach()
        n_samples, dim = x.shape
        cap = self.max_nodes
        gen = torch.Generator().manual_seed(self.seed)
        weights = x.new_zeros(cap, dim)
        firing = x.new_zeros(cap)
        ages = torch.full((cap, cap), NO_EDGE, dtype=torch.int64, device=x.device)
        first = torch.randperm(n_samples, generator=gen)[:2].to(x.device)  # step 1
        weights[:2] = x[first]
        firing[:2] = self.h_0
        n = 2
        self.history = []
        qe_prev = math.inf
        with torch.no_grad():
            for epoch in range(self.max_epochs):
                order = torch.randperm(n_samples, generator=gen) if self.shuffle else None
                samples = x if order is None else x[order.to(x.device)]
                n, inserted, removed = self._epoch(samples, weights, ages, firing, n)
                qe = _quantisation_error(x, weights[:n])
                self.history.append(
                    {"epoch": epoch, "n_nodes": n, "inserted": inserted, "removed": removed,
                     "qe": qe}
                )  # fmt: skip
                if epoch > 0 and inserted == 0 and abs(qe_prev - qe) <= self.tol * qe_prev:
                    break
                qe_prev = qe
        self._freeze(weights[:n], ages[:n, :n], firing[:n])
        return self

    def refit(self, data: Tensor) -> GWR:
        """Discard the current map (if any) and grow a new one on ``data``."""
        self.fitted.fill_(False)
        return self.fit(data)

    def _epoch(
        self, samples: Tensor, weights: Tensor, ages: Tensor, firing: Tensor, n: int
    ) -> tuple[int, int, int]:
        """One pass of steps 2-8 over ``samples`` (:func:`navhrl.modules.gwr_steps.grow`).
        Returns (n, nodes inserted, nodes removed)."""
        h_star, k_b, k_n = self._habituation_factors()
        return grow(
            samples, weights, ages, firing, n,
            radius2=self.insertion_radius**2, h_T=self.h_T, eps_b=self.eps_b, eps_n=self.eps_n,
            h_0=self.h_0, a_max=self.a_max, cap=self.max_nodes, h_star=h_star, k_b=k_b, k_n=k_n,
        )  # fmt: skip

    def _freeze(self, weights: Tensor, ages: Tensor, firing: Tensor) -> None:
        adjacency = ages >= 0
        self.weights = weights.clone()
        self.adjacency = adjacency.clone()
        self.ages = torch.where(adjacency, ages, torch.zeros_like(ages))
        self.firing = firing.clone()
        self.node_count = torch.tensor(weights.shape[0], dtype=torch.int64, device=weights.device)
        self.fitted = torch.ones((), dtype=torch.bool, device=weights.device)

    # ------------------------------------------------------------------ lookup
    def _check_input(self, x: Tensor) -> Tensor:
        if not self.is_fitted:
            raise RuntimeError(
                "this GWR is not fitted (0 nodes): call fit(data) or GWR.fit_to_size(data, "
                "n_nodes) first, or load_state_dict() of a fitted map"
            )
        x = torch.as_tensor(x)
        if x.ndim == 0 or x.shape[-1] != self.dim:
            got = "a scalar" if x.ndim == 0 else f"last dimension {x.shape[-1]}"
            raise ValueError(
                f"input has {got} (shape {tuple(x.shape)}) but the map was fitted on "
                f"{self.dim}-dimensional data: expected shape [..., {self.dim}]"
            )
        x = x.to(dtype=self.weights.dtype)
        check_finite(x, "input")
        return x

    def distances(self, x: Tensor) -> Tensor:
        """Euclidean distances ``[..., n_nodes]`` of inputs ``[..., D]`` to every node."""
        x = self._check_input(x)
        flat = x.reshape(-1, self.dim)
        if flat.shape[0] <= _CHUNK:
            d = _cdist(flat, self.weights)
        else:
            d = torch.cat([_cdist(chunk, self.weights) for chunk in flat.split(_CHUNK)])
        return d.reshape(*x.shape[:-1], self.weights.shape[0])

    def activities(self, x: Tensor) -> Tensor:
        """Activities ``[..., n_nodes]`` of every node (the ``activity`` variant of step 4)."""
        return self.activity_at(self.distances(x))

    def forward(self, x: Tensor, return_activities: bool = False) -> Tensor | tuple[Tensor, Tensor]:
        """Best-matching node ``[...]`` (int64) of inputs ``[..., D]``; optionally activities."""
        d = self.distances(x)
        node = d.argmin(-1)
        if return_activities:
            return node, self.activity_at(d)
        return node

    def quantisation_error(self, data: Tensor) -> float:
        """Mean Euclidean distance of ``data`` (``[N, D]``) to its best-matching node."""
        return float(self.distances(data).min(-1).values.mean())

    # ------------------------------------------------------------------ sized maps
    @classmethod
    def fit_to_size(cls, data: Tensor, n_nodes: int, *, max_fits: int = 40, **kwargs: Any) -> GWR:
        """Fit a map with exactly ``n_nodes`` nodes by searching the insertion threshold.

        The search runs over the insertion radius ``r`` in log space (``a_T`` follows as the
        activity at distance ``r``, so this is a search over ``a_T`` in (0, 1)): a bracket from
        ``1e-3`` times to once the data's diameter is narrowed by log-log interpolation of the
        size (extrapolation with ``size ~ r^-2`` while only one end is measured). The size is
        a noisy step function of ``r``: once the bracket is narrower than 2 % in radius without
        a hit, the search reopens a +-10 % bracket there with seed ``seed + 1`` (then
        ``seed + 2``, ...). Deterministic given ``seed``; the returned map's ``seed`` and
        ``a_T`` are those of the successful fit, so ``GWR(**gwr.config()).fit(data)`` repeats it,
        and ``gwr.search`` lists every trial as ``(n_nodes, a_T, seed)``.

        Args:
            data: ``[N, D]`` samples.
            n_nodes: requested map size (>= 2).
            max_fits: search budget, in fits.
            **kwargs: other constructor arguments (not ``a_T``). ``max_nodes`` defaults to
                ``2 * n_nodes + 10`` so that over-grown trial maps stay cheap.

        Raises:
            ValueError: if no fit within ``max_fits`` has exactly ``n_nodes`` nodes; the message
                names the closest sizes found below and above, with their ``a_T``.
        """
        from navhrl.modules.gwr_size import fit_to_size

        return fit_to_size(cls, data, n_nodes, max_fits=max_fits, **kwargs)


# ---------------------------------------------------------------------- utilities
def _cdist(x: Tensor, w: Tensor) -> Tensor:
    # Exact differences (no |x|^2 - 2xw + |w|^2 expansion), so lookups match fitting.
    return torch.cdist(x, w, compute_mode="donot_use_mm_for_euclid_dist")


def _quantisation_error(x: Tensor, weights: Tensor) -> float:
    total = sum(float(_cdist(chunk, weights).min(1).values.sum()) for chunk in x.split(_CHUNK))
    return total / x.shape[0]
