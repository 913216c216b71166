"""Navigation benchmarks (issue 5): image -> action latency, and training throughput.

Latency: one 40 x 320 panorama through the place-cell network (hierarchical SFA + ICA), the
PC-GWR (best-matching node), H_DQN (subgoal) and L_DQN (action), one thread, median of
``--repeats`` (goal: <= 2 ms; the paper: 0.75 s on an i5-6200U). Rendering is not included.

Throughput: training env steps per second *with learning included* (NavigationTrainer on the
pose-grid cache of the same networks) for the paper's update schedule (1 robot, one mini-batch of
32 per step) and for batched robots with fewer but larger updates; plus rows without learning and
with live rendering + encoding, to show what limits it. The estimated duration of a 44,000-episode
run (Figure 9) is given for mean episode lengths of 427 (Table 2's HRL) and 1000 (the cap).

    python -m benchmarks.bench_navigate [--smoke] [--threads 1] [--steps 2000] [--only GROUP ...]
        [overrides ...]

The ``evaluations`` rows train with the config's evaluations (``agent.eval_every``; e.g.
``agent.eval_every=100`` for a shorter run) inline and in a forked process, side by side.

It uses the cached networks of the default config, or of the config the Hydra ``overrides`` give
(e.g. ``experiment=paper``; ``navhrl stage=maps`` trains them; the first call trains them if
missing, which takes long); ``--smoke`` uses ``debug=smoke``'s tiny networks. Every row runs
the default recipe (``agent=hrl``: the 8-step action repeat, hindsight relabels) with the robots
and schedule it names; the rows ``agent=hrl`` keep the config's own schedule (256 robots; one
L_DQN update of 256 per 32 stored decisions at ``experiment=laptop``, one per 8 at
``experiment=paper``), once with the config's robots and once with 64, side by side;
``samples/step`` is measured (L_DQN samples per env step).
"""

from __future__ import annotations

import argparse
import statistics
import threading
import time
from collections.abc import Callable

import torch
from tensordict import TensorDict
from torch.nn import functional as F

from benchmarks.common import median_seconds, report
from navhrl.cli import compose_config
from navhrl.modules.qnets import H_DQN, L_DQN
from navhrl.stages.cells import trained_encoders
from navhrl.stages.common import make_renderer
from navhrl.stages.maps import trained_maps
from navhrl.stages.navigate import (
    PAPER_EPISODES,
    agent_config,
    env_factory,
    make_trainer,
    pose_cache,
)
from navhrl.trainers.learner import DoubleDQN


def latency_rows(net, gwr, renderer, n_cells: int, repeats: int) -> list[dict]:
    world = renderer.world
    img = renderer.render(torch.tensor([world.layout.start]), torch.tensor([0.7]))
    high, low = H_DQN(n_cells, gwr.n_nodes).eval(), L_DQN(n_cells, gwr.n_nodes).eval()

    @torch.inference_mode()
    def image_to_action():
        cells = net(img)
        node = gwr(cells)
        goal = high(cells).argmax(-1)
        action = low(cells, F.one_hot(goal, gwr.n_nodes).float()).argmax(-1)
        return node, action

    with torch.inference_mode():
        cells = net(img)
        goal = F.one_hot(high(cells).argmax(-1), gwr.n_nodes).float()
        parts = {
            "place-cell network": lambda: net(img),
            "PC-GWR node": lambda: gwr(cells),
            "H_DQN": lambda: high(cells).argmax(-1),
            "L_DQN": lambda: low(cells, goal).argmax(-1),
            "image -> action (all)": image_to_action,
        }
        rows = []
        for what, fn in parts.items():
            ms = 1e3 * median_seconds(fn, repeats=repeats, warmup=5)
            rows.append({"what": f"latency: {what}", "ms": ms})
    return rows


def _torchrl_loss(learner: DoubleDQN) -> None:
    """Make ``learner`` train through TorchRL's ``DQNLoss`` forward (the same loss, tested
    equal) instead of its tensor path: the reference the rows are compared with. ``DQNLoss``'s
    actor reads an action mask at ``s`` too, where the transitions carry one only at ``s'``
    (L_DQN's no-reverse rule): there every action is allowed, as for the taken one."""
    key = learner.action_mask_key

    def loss(batch):
        if key is not None and batch.get(key, None) is None:
            batch = batch.clone(False)
            batch[key] = torch.ones(*batch.shape, learner.n_actions, dtype=torch.bool)
        return learner.loss(batch)["loss"]

    learner.td_loss = loss
    learner.replayed_features = False


def update_rows(agent, n_cells: int, n_nodes: int, repeats: int) -> list[dict]:
    """One L_DQN optimiser step (batch, Huber/clip as configured) through the learner's tensor
    path and through ``DQNLoss``, and its FLOP floor: three forward passes (Q(s), Q(s') online,
    Q(s') target) plus a backward pass (about two forwards) at the rate of a
    ``[batch, 128] @ [128, 128]`` matmul measured here."""
    low, batch = agent.low, agent.low.batch_size
    learner = DoubleDQN(
        L_DQN(n_cells, n_nodes, hidden=low.hidden), ["place_cells", "subgoal"], 8, lr=low.lr,
        buffer_size=low.buffer_size, batch_size=batch, loss_function=agent.loss_function,
        max_grad_norm=agent.max_grad_norm,
    )  # fmt: skip
    n = 4 * batch
    subgoal = lambda: F.one_hot(torch.randint(n_nodes, (n,)), n_nodes).float()  # noqa: E731
    learner.extend(
        TensorDict(
            place_cells=torch.randn(n, n_cells),
            subgoal=subgoal(),
            action=torch.randint(8, (n,)),
            next=TensorDict(
                place_cells=torch.randn(n, n_cells),
                subgoal=subgoal(),
                reward=torch.randn(n, 1),
                done=torch.zeros(n, 1, dtype=torch.bool),
                terminated=torch.zeros(n, 1, dtype=torch.bool),
                batch_size=[n],
            ),
            batch_size=[n],
        )  # fmt: skip
    )
    sample = learner.buffer.sample(batch)
    run = 8  # updates per learn() call, as at experiment=paper's schedule (about 5-6)

    def learn():
        learner.credit = float(run)
        learner.learn()

    replayed = 1e3 * median_seconds(learn, repeats=repeats, warmup=5) / run
    fast = 1e3 * median_seconds(lambda: learner.update(sample), repeats=repeats, warmup=5)
    _torchrl_loss(learner)
    reference = 1e3 * median_seconds(lambda: learner.update(sample), repeats=repeats, warmup=5)
    widths = [n_cells + n_nodes, *low.hidden, 8]
    macs = sum(a * b for a, b in zip(widths[:-1], widths[1:], strict=True))
    flops = 2 * batch * macs * (3 + 2)
    x, w = torch.randn(batch, 128), torch.randn(128, 128)
    rate = 2 * batch * 128 * 128 / median_seconds(lambda: x @ w, repeats=200, warmup=10)
    floor = 1e3 * flops / rate
    return [
        {"what": "L_DQN update: FLOP floor", "ms": floor, "x_floor": 1.0,
         "gflop_s": rate / 1e9},
        {"what": f"L_DQN update: navhrl learn() ({run} per call, incl. sampling)",
         "ms": replayed, "x_floor": replayed / floor},
        {"what": "L_DQN update: navhrl (td_loss)", "ms": fast, "x_floor": fast / floor},
        {"what": "L_DQN update: TorchRL DQNLoss forward", "ms": reference,
         "x_floor": reference / floor},
    ]  # fmt: skip


def act_rows(agent, n_cells: int, n_nodes: int, repeats: int) -> list[dict]:
    """One epsilon-greedy L_DQN decision for ``agent.envs`` robots (with the no-reverse mask)
    through TorchRL's ``QValueActor -> EGreedyModule`` and through ``DoubleDQN.act``'s tensor
    path (the same actions from the same draws), side by side."""
    learner = DoubleDQN(
        L_DQN(n_cells, n_nodes, hidden=agent.low.hidden), ["place_cells", "subgoal"], 8,
        lr=agent.low.lr, action_mask_key="action_mask", eps_init=0.5, eps_end=0.5,
    )  # fmt: skip
    n = agent.envs
    obs = TensorDict(
        place_cells=torch.randn(n, n_cells),
        subgoal=F.one_hot(torch.randint(n_nodes, (n,)), n_nodes).float(),
        action_mask=torch.rand(n, 8) < 0.8,
        batch_size=[n],
    )
    obs["action_mask"][:, 0] = True

    def modules():
        return learner.policy(obs.select(*learner.act_keys))["action"]

    with torch.no_grad():
        torchrl = 1e3 * median_seconds(modules, repeats=repeats, warmup=5)
        tensors = 1e3 * median_seconds(lambda: learner.act(obs, True), repeats=repeats, warmup=5)
    return [
        {"what": f"L_DQN act ({n} robots): TorchRL modules", "ms": torchrl, "x_torchrl": 1.0},
        {"what": f"L_DQN act ({n} robots): DoubleDQN.act", "ms": tensors,
         "x_torchrl": tensors / torchrl},
    ]  # fmt: skip


def throughput_row(
    name: str,
    agent,
    make_env,
    setup: dict,
    steps: int,
    learn: bool,
    torchrl: bool = False,
) -> dict:
    trainer = make_trainer(agent, {**setup, "make_env": make_env})
    if torchrl:
        for learner in (trainer.low, trainer.high):
            if learner is not None:
                _torchrl_loss(learner)
    if not learn:
        trainer.low.learn = lambda: 0
        if trainer.high is not None:
            trainer.high.learn = lambda: 0
    warm = max(1, max(agent.low.warmup, agent.high.warmup) // agent.envs + 1)
    trainer.run_steps(warm)  # fill the memories past their warm-up
    trainer.episodes = max(trainer.episodes, agent.phase1_episodes)  # phase 2: both levels learn
    t = dict(trainer.timings)
    steps0, updates0, start = trainer.env_steps, trainer.low.updates, time.perf_counter()
    trainer.run_steps(max(1, steps // agent.envs))
    wall = time.perf_counter() - start
    n = trainer.env_steps - steps0
    learn_s = trainer.timings["learn"] - t["learn"]
    sps = n / wall
    return {
        "what": name,
        "envs": agent.envs,
        "batch": agent.low.batch_size,
        # L_DQN samples per env step, as measured (updates follow the stored transitions, whose
        # number per env step depends on the action repeat and the hindsight relabels)
        "samples/step": agent.low.batch_size * (trainer.low.updates - updates0) / max(n, 1),
        "steps_per_s": sps,
        "learn_%": 100 * learn_s / wall,
        "h_44k@427": PAPER_EPISODES * 427 / sps / 3600,
        "h_44k@1000": PAPER_EPISODES * 1000 / sps / 3600,
    }


def _phase2_trainer(agent, make_env, setup: dict):
    """A trainer past its memories' warm-up, in phase 2 (both levels learn)."""
    agent.eval_episodes = 1
    trainer = make_trainer(agent, {**setup, "make_env": make_env})
    trainer.run_steps(max(1, max(agent.low.warmup, agent.high.warmup) // agent.envs + 1))
    trainer.episodes = max(trainer.episodes, agent.phase1_episodes)
    return trainer


def _alternated(
    trainer, steps: int, blocks: int, configure: Callable[[bool], None], finish=None
) -> tuple[float, float]:
    """Env steps/s of the training loop with ``configure(False)`` and ``configure(True)``,
    alternating in ``blocks`` blocks of about ``steps / blocks`` env steps each (``finish``
    runs at the end of each block, timed); medians ``(False, True)``."""
    per_block = max(1, steps // blocks // trainer.cfg.envs)
    rates: dict[bool, list[float]] = {False: [], True: []}
    for _ in range(blocks):
        for variant in (False, True):
            configure(variant)
            start, steps0 = time.perf_counter(), trainer.env_steps
            trainer.run_steps(per_block)
            if finish is not None:
                finish()
            rates[variant].append((trainer.env_steps - steps0) / (time.perf_counter() - start))
    return statistics.median(rates[False]), statistics.median(rates[True])


def replayed_rows(agent, make_env, setup: dict, steps: int, blocks: int = 6) -> list[dict]:
    """The default recipe's trainer with the sample's features computed once per ``learn()``
    (``DoubleDQN.replayed_features``) against each mini-batch through ``DoubleDQN.update`` (the
    same updates to the bit): one trainer, the two alternating in ``blocks`` blocks; medians."""
    trainer = _phase2_trainer(agent, make_env, setup)
    learners = [x for x in (trainer.low, trainer.high) if x is not None]

    def configure(replayed: bool) -> None:
        for learner in learners:
            learner.replayed_features = replayed

    reference, fast = _alternated(trainer, steps, blocks, configure)
    name = f"HRL, agent=hrl ({agent.envs} robots), alternated"
    return [
        {"what": f"{name}: an update per mini-batch", "envs": agent.envs,
         "steps_per_s": reference, "x_per_batch": 1.0},
        {"what": f"{name}: features once per learn()", "envs": agent.envs,
         "steps_per_s": fast, "x_per_batch": fast / reference},
    ]  # fmt: skip


def overlap_rows(agent, make_env, setup: dict, steps: int, blocks: int = 6) -> list[dict]:
    """How much a second thread could give: each training step's updates run in a thread while
    the next step acts and steps the env, against the loop as it is; one trainer, the two
    alternating in ``blocks`` blocks; medians. An upper bound of the overlap's gain: the thread
    updates the weights while acting reads them, with no copy for the actor and no lock (a
    sound version pays for those too), so its learning is not meaningful, only its speed."""
    trainer = _phase2_trainer(agent, make_env, setup)
    learners = [x for x in (trainer.low, trainer.high) if x is not None]
    learn = {id(x): x.learn for x in learners}
    pending: list[threading.Thread] = []

    def join() -> None:
        if pending:
            pending.pop().join()

    def learn_in_thread() -> int:
        join()
        pending.append(threading.Thread(target=lambda: [learn[id(x)]() for x in learners]))
        pending[0].start()
        return 0

    def configure(threaded: bool) -> None:
        for x in learners:
            x.learn = learn[id(x)]
        if threaded:
            trainer.low.learn = learn_in_thread
            if trainer.high is not None:
                trainer.high.learn = lambda: 0

    serial, threaded = _alternated(trainer, steps, blocks, configure, join)
    name = f"HRL, agent=hrl ({agent.envs} robots), alternated"
    return [
        {"what": f"{name}: updates after each step", "envs": agent.envs,
         "steps_per_s": serial, "x_serial": 1.0},
        {"what": f"{name}: updates in a thread beside the next step (upper bound)",
         "envs": agent.envs, "steps_per_s": threaded, "x_serial": threaded / serial},
    ]  # fmt: skip


def pipelined_rows(agent, make_env, setup: dict, steps: int, blocks: int = 6) -> list[dict]:
    """The training loop with each step's storing and updates in a forked learner process
    while the next step acts (``agent.pipelined_learning``; the policy one step staler), against
    the loop as it is; one trainer, the two alternating in ``blocks`` blocks (each pipelined
    block forks the process, and hands the learners' state back at its end: timed); medians."""
    trainer = _phase2_trainer(agent, make_env, setup)

    def configure(pipelined: bool) -> None:
        trainer.cfg.pipelined_learning = pipelined

    inline, pipelined = _alternated(trainer, steps, blocks, configure)
    name = f"HRL, agent=hrl ({agent.envs} robots), alternated"
    return [
        {"what": f"{name}: learning after acting", "envs": agent.envs,
         "steps_per_s": inline, "x_inline": 1.0},
        {"what": f"{name}: learning in a forked process beside the next step",
         "envs": agent.envs, "steps_per_s": pipelined, "x_inline": pipelined / inline},
    ]  # fmt: skip


def evaluation_rows(
    agent, make_env, setup: dict, blocks: int = 3, intervals: int = 3
) -> list[dict]:
    """Training with its greedy evaluations (every ``agent.eval_every`` episodes, the fixed
    start and the validation starts as configured) run inline against in a forked process
    (:mod:`navhrl.trainers.background_evaluation`): one trainer, the two alternating in
    ``blocks`` blocks of ``intervals`` evaluation intervals each; medians of env steps/s. Each
    block is one ``train()`` call whose last evaluation is waited for, so the forked process
    hides at most ``intervals - 1`` of a block's evaluations: the row understates what it hides
    in a run, where only the last one is waited for."""
    trainer = make_trainer(agent, {**setup, "make_env": make_env})
    trainer.run_steps(max(1, max(agent.low.warmup, agent.high.warmup) // agent.envs + 1))
    trainer.episodes = max(trainer.episodes, agent.phase1_episodes)
    every = agent.eval_every
    rates: dict[bool, list[float]] = {False: [], True: []}
    shares: list[float] = []
    for _ in range(blocks):
        for background in (False, True):
            trainer.cfg.background_evaluation = background
            trainer.next_eval = trainer.episodes - trainer.episodes % every + every
            start, steps0, eval0 = time.perf_counter(), trainer.env_steps, trainer.timings["eval"]
            trainer.train(trainer.next_eval + (intervals - 1) * every)
            wall = time.perf_counter() - start
            rates[background].append((trainer.env_steps - steps0) / wall)
            if not background:
                shares.append((trainer.timings["eval"] - eval0) / wall)
    inline, forked = statistics.median(rates[False]), statistics.median(rates[True])
    trainer.cfg.background_evaluation = True
    forks = trainer._evaluates_in_background()
    where = "in a forked process" if forks else "asked for a forked process, ran inline (no core)"
    name = f"HRL, agent=hrl ({agent.envs} robots), evaluations every {every} episodes"
    return [
        {"what": f"{name}, inline ({100 * statistics.median(shares):.0f}% of the time)",
         "envs": agent.envs, "steps_per_s": inline, "x_inline": 1.0},
        {"what": f"{name}, {where}", "envs": agent.envs,
         "steps_per_s": forked, "x_inline": forked / inline},
    ]  # fmt: skip


def throughput_runs(cfg, cached, live, steps: int) -> list[tuple]:
    """The throughput rows: ``(name, agent config, env factory, learn, env steps)``; ``learn``
    is True, False (acting and env only) or ``"torchrl"`` (through ``DQNLoss``)."""
    base = agent_config(cfg)
    base.eval_episodes = 1
    base64 = agent_config(cfg)  # the same recipe with 64 robots per batched step
    base64.eval_episodes, base64.envs = 1, 64

    def agent(envs: int, batch: int, ratio: float, kind: str = "hrl"):
        a = agent_config(cfg)
        a.kind, a.envs, a.eval_episodes = kind, envs, 1
        for level in (a.low, a.high):
            level.batch_size, level.updates_per_transition = batch, ratio
            level.update_scale = 1.0
            level.warmup = max(batch, 64)
        return a

    return [
        ("HRL, paper schedule (Algorithm 1)", agent(1, 32, 1.0), cached, True, steps // 4),
        (f"HRL, agent=hrl ({base.envs} robots)", base, cached, True, steps),
        ("HRL, agent=hrl (64 robots)", base64, cached, True, steps),
        ("HRL, agent=hrl, TorchRL DQNLoss", base, cached, "torchrl", steps // 4),
        ("HRL, batched, 32 samples/step", agent(64, 256, 1 / 8), cached, True, steps),
        (
            "HRL, batched, 32 samples/step, TorchRL DQNLoss",
            agent(64, 256, 1 / 8),
            cached,
            "torchrl",
            steps,
        ),
        ("HRL, batched, 8 samples/step", agent(64, 256, 1 / 32), cached, True, steps),
        (
            "D-DQN, batched, 8 samples/step",
            agent(64, 256, 1 / 32, "ddqn"),
            cached,
            True,
            steps,
        ),
        ("HRL, batched, acting + env only", agent(64, 256, 0.0), cached, False, steps),
        (
            "HRL, live render + SFA, acting only",
            agent(16, 256, 0.0),
            live,
            False,
            max(64, steps // 8),
        ),
    ]


#: the groups of rows, in the order they run
GROUPS = (
    "latency", "update", "act", "throughput", "replayed", "overlap", "pipelined", "evaluations"
)  # fmt: skip


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--smoke", action="store_true", help="debug=smoke's tiny networks")
    parser.add_argument("--threads", type=int, default=1, help="torch intra-op threads")
    parser.add_argument("--repeats", type=int, default=50)
    parser.add_argument("--steps", type=int, default=2000, help="env steps per throughput row")
    parser.add_argument(
        "--cache-spacing",
        type=float,
        default=2.0,
        help="pose-grid step of the benchmark's cache (lookups cost the same)",
    )
    parser.add_argument(
        "--only", nargs="+", choices=GROUPS, help="run these groups of rows (default: all)"
    )
    parser.add_argument("overrides", nargs="*", help="Hydra overrides, e.g. experiment=paper")
    args = parser.parse_args()
    torch.set_num_threads(args.threads)
    overrides = ["stage=navigate", "progress=false", f"agent.cache_spacing={args.cache_spacing}"]
    overrides += ["debug=smoke"] * args.smoke + args.overrides
    cfg = compose_config(overrides)
    nets, _, _ = trained_encoders(cfg)
    maps, data, folder = trained_maps(cfg)
    net, gwr = nets["place_cells"], maps["pc_gwr"]
    renderer = make_renderer(cfg)
    n_cells = int(data["pc_cells"].shape[-1])
    groups = set(args.only or GROUPS)
    rows = []
    if "latency" in groups:
        rows += latency_rows(net, gwr, renderer, n_cells, args.repeats)
    if "update" in groups:
        rows += update_rows(agent_config(cfg), n_cells, gwr.n_nodes, args.repeats)
    if "act" in groups:
        rows += act_rows(agent_config(cfg), n_cells, gwr.n_nodes, args.repeats)
    cache = pose_cache(cfg, renderer, net, folder)
    setup = {
        "n_cells": n_cells,
        "n_nodes": gwr.n_nodes,
        "node_cells": None,
        "cell_stats": None,
        "edges": gwr.edges,
    }
    cached, live = env_factory(cfg, renderer, cache, gwr), env_factory(cfg, renderer, net, gwr)

    runs = throughput_runs(cfg, cached, live, args.steps)
    for name, a, make_env, learn, steps in runs if "throughput" in groups else []:
        torchrl = learn == "torchrl"
        rows.append(throughput_row(name, a, make_env, setup, steps, bool(learn), torchrl))
    if "replayed" in groups:
        rows += replayed_rows(agent_config(cfg), cached, setup, args.steps)
    if "overlap" in groups:
        rows += overlap_rows(agent_config(cfg), cached, setup, args.steps)
    if "pipelined" in groups:
        rows += pipelined_rows(agent_config(cfg), cached, setup, args.steps)
    if "evaluations" in groups:
        rows += evaluation_rows(agent_config(cfg), cached, setup)
    report(
        "navigate" + ("_smoke" if args.smoke else ""),
        rows,
        [
            "what",
            "ms",
            "x_floor",
            "x_torchrl",
            "x_per_batch",
            "x_serial",
            "x_inline",
            "gflop_s",
            "envs",
            "batch",
            "samples/step",
            "steps_per_s",
            "learn_%",
            "h_44k@427",
            "h_44k@1000",
        ],
    )


if __name__ == "__main__":
    main()
