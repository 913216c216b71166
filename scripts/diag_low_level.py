"""Diagnostic (issue 5): can the low level learn to reach an adjacent map node from this state?

A plain-torch Double DQN with the paper's low-level rewards (+0.2 at the subgoal node, -1 on a
collision, -0.01 per step; 100-step options) trains on goals drawn among the current node's
spatial neighbours, with 64 robots on a pose-grid cache, and prints the greedy success at reaching
a random adjacent node within 100 steps from 512 fixed random starts. The state is an oracle code
of the true pose (Gaussian bumps + heading cos/sin) with k-means nodes, or, with ``--cache``,
the place cells (``--feat cache``) and/or PC-GWR nodes (``--nodesrc cache``) of a stage's
``pose_cache-<spacing>.safetensors`` (spacing 0.5). Results: docs/navigation.md, "Session 3".

    python scripts/diag_low_level.py --her 1 --ratio 32 --steps 300000 \
        [--cache outputs/cache/maps/<hash>/pose_cache-0.5.safetensors --feat cache|oracle \
         --nodesrc cache|kmeans --quantile 1 --headavg 1]
"""

import argparse
import copy
import json
import math
import time

import torch
import torch.nn as nn
import torch.nn.functional as F
from oracle_code import oracle_cache

from navhrl.cli import compose_config
from navhrl.envs.motion import compass_step
from navhrl.envs.pose_cache import N_HEADINGS, PoseCodeCache
from navhrl.stages.common import make_renderer

p = argparse.ArgumentParser()
p.add_argument("--steps", type=int, default=300_000)  # env steps (all robots)
p.add_argument("--B", type=int, default=64)
p.add_argument("--lr", type=float, default=1e-4)
p.add_argument("--batch", type=int, default=256)
p.add_argument("--ratio", type=float, default=8)  # samples per env step
p.add_argument("--C", type=int, default=250)
p.add_argument("--buffer", type=int, default=8000)
p.add_argument("--ez", type=int, default=1)
p.add_argument("--nstep", type=int, default=1)
p.add_argument("--her", type=int, default=0)
p.add_argument("--eps_frac", type=float, default=0.9)
p.add_argument("--cache", default="")
p.add_argument("--feat", default="cache")  # cache | oracle (with --cache: which part to swap)
p.add_argument("--nodesrc", default="cache")  # cache | kmeans
p.add_argument("--quantile", type=int, default=0)
p.add_argument("--headavg", type=int, default=0)
p.add_argument("--headnorm", type=int, default=0)
p.add_argument(
    "--headonehot", type=int, default=0
)  # append the heading (one-hot) to the cells  # standardise the cells per heading
p.add_argument("--rbf", type=int, default=0)
p.add_argument(
    "--rbfhead", type=int, default=0
)  # >0: RBF centres per heading, 8 blocks  # >0: RBF features of the standardised cells
p.add_argument("--nodes", type=int, default=14)
p.add_argument("--seed", type=int, default=0)
p.add_argument("--step_r", type=float, default=-0.01)
p.add_argument("--dueling", type=int, default=0)
p.add_argument("--heads", type=int, default=0)
p.add_argument("--hidden", type=int, default=128)
p.add_argument("--herk", type=int, default=0)  # >0: relabel up to K steps per node entry
p.add_argument("--repeat", type=int, default=1)  # repeat an action <= n steps (or a node change)
p.add_argument("--unit", type=int, default=0)  # 1: the z-scored cells' direction (as the map)
a = p.parse_args()
torch.set_num_threads(1)
torch.manual_seed(a.seed)
cfg = compose_config(["experiment=laptop"])
world = make_renderer(cfg).world
spacing = 0.5
cache = oracle_cache(world, spacing, a.nodes)
nx, ny = cache.shape
n_nodes = a.nodes
if a.cache:
    real = PoseCodeCache.load(a.cache)
    assert real.spacing == spacing and real.shape == cache.shape
    cells_ = real.cells if a.feat == "cache" else cache.cells
    nodes_src = real.nodes if a.nodesrc == "cache" else cache.nodes
    n_nodes = int(nodes_src.max()) + 1
    cache = PoseCodeCache(real.origin, spacing, cells_, nodes_src, real.free)
    print("feat", a.feat, "nodes", a.nodesrc, "n_nodes", n_nodes)
C = cache.n_cells
if a.quantile:
    X = cache.cells[cache.free].reshape(-1, C)
    srt = X.sort(0).values  # [N, C]
    N_ = srt.shape[0]
    flatc = cache.cells.reshape(-1, C)
    rank = torch.stack(
        [torch.searchsorted(srt[:, k].contiguous(), flatc[:, k].contiguous()) for k in range(C)], -1
    ).float()
    u = ((rank + 0.5) / (N_ + 1)).clamp(1e-4, 1 - 1e-4)
    z = torch.special.ndtri(u)
    cache = PoseCodeCache(
        cache.origin, spacing, z.reshape(cache.cells.shape), cache.nodes, cache.free
    )
    print("quantile-transformed")
if a.headavg:
    m = cache.cells.mean(2, keepdim=True).expand_as(cache.cells).contiguous()
    cache = PoseCodeCache(cache.origin, spacing, m, cache.nodes, cache.free)
    print("heading-averaged cells")
if a.headnorm:
    X = cache.cells[cache.free]  # [P, 8, C]
    mh, sh = X.mean(0), X.std(0).clamp(min=1e-6)  # per heading
    z = (cache.cells - mh) / sh
    cache = PoseCodeCache(cache.origin, spacing, z.contiguous(), cache.nodes, cache.free)
    print("per-heading standardised cells")
if a.headonehot:
    oh = torch.eye(8)[None, None].expand(*cache.cells.shape[:2], 8, 8)
    cache = PoseCodeCache(
        cache.origin,
        spacing,
        torch.cat([cache.cells, oh], -1).contiguous(),
        cache.nodes,
        cache.free,
    )
    C = cache.n_cells
    print("cells + heading one-hot")
if a.rbfhead:
    K = a.rbfhead
    X = cache.cells[cache.free]  # [P, 8, C]
    m0, s0 = X.reshape(-1, C).mean(0), X.reshape(-1, C).std(0).clamp(min=1e-6)
    out = torch.zeros(*cache.cells.shape[:3], 8 * K)
    for h in range(8):
        Zs = ((X[:, h] - m0) / s0).clamp(-5, 5)
        gk = torch.Generator().manual_seed(h)
        cent = Zs[torch.randperm(len(Zs), generator=gk)[:K]].clone()
        for _ in range(15):
            lab = torch.cdist(Zs, cent).argmin(1)
            cnt = torch.bincount(lab, minlength=K).clamp(min=1)
            cent = torch.zeros_like(cent).index_add_(0, lab, Zs) / cnt[:, None]
        dnn = torch.cdist(cent, cent)
        dnn.fill_diagonal_(float("inf"))
        width = dnn.min(1).values.median()
        allz = ((cache.cells[:, :, h] - m0) / s0).clamp(-5, 5).reshape(-1, C)
        f = torch.exp(-(torch.cdist(allz, cent) ** 2) / (2 * width**2))
        out[:, :, h, h * K : (h + 1) * K] = f.reshape(*cache.cells.shape[:2], K)
    cache = PoseCodeCache(cache.origin, spacing, out, cache.nodes, cache.free)
    C = 8 * K
    print("per-heading rbf", K)
if a.rbf:
    X = cache.cells[cache.free].reshape(-1, C)
    m0, s0 = X.mean(0), X.std(0).clamp(min=1e-6)
    Zs = ((X - m0) / s0).clamp(-5, 5)
    gk = torch.Generator().manual_seed(0)
    cent = Zs[torch.randperm(len(Zs), generator=gk)[: a.rbf]].clone()
    for _ in range(15):
        lab = torch.cat(
            [torch.cdist(Zs[j : j + 8192], cent).argmin(1) for j in range(0, len(Zs), 8192)]
        )
        cnt = torch.bincount(lab, minlength=a.rbf).clamp(min=1)
        cent = torch.zeros_like(cent).index_add_(0, lab, Zs) / cnt[:, None]
    dnn = torch.cdist(cent, cent)
    dnn.fill_diagonal_(float("inf"))
    width = dnn.min(1).values.median()
    allz = ((cache.cells.reshape(-1, C) - m0) / s0).clamp(-5, 5)
    feats = torch.cat(
        [
            torch.exp(-(torch.cdist(allz[j : j + 8192], cent) ** 2) / (2 * width**2))
            for j in range(0, len(allz), 8192)
        ]
    )
    cache = PoseCodeCache(
        cache.origin, spacing, feats.reshape(*cache.cells.shape[:3], a.rbf), cache.nodes, cache.free
    )
    C = a.rbf
    print("rbf features", a.rbf, "width", float(width))
freemask = cache.free
allcells = cache.cells[freemask].reshape(-1, C)
mu, sd = allcells.mean(0), allcells.std(0).clamp(min=1e-6)
# adjacency of nodes from neighbouring free grid points (any heading)
adj = torch.zeros(n_nodes, n_nodes, dtype=torch.bool)
nd = cache.nodes
for di, dj in ((1, 0), (0, 1)):
    f2 = freemask[: nx - di, : ny - dj] & freemask[di:, dj:]
    a1 = nd[: nx - di, : ny - dj][f2].reshape(-1)
    a2 = nd[di:, dj:][f2].reshape(-1)
    adj[a1, a2] = True
    adj[a2, a1] = True
adj.fill_diagonal_(False)
print("mean degree", adj.sum(1).float().mean().item())


def lookup(pos, hk):
    """Cells and node at the nearest grid pose of positions and compass heading indices."""
    return cache.lookup(pos, hk.float() * (2 * math.pi / N_HEADINGS))


gen = torch.Generator().manual_seed(a.seed)


def sample_start(n):
    pos = world.sample_free(n, 1.0, gen)
    hk = torch.randint(8, (n,), generator=gen)
    _, nodes_ = lookup(pos, hk)
    w = adj[nodes_].float()
    goal = torch.multinomial(w, 1, generator=gen)[:, 0]
    return pos, hk, goal


def q_in(cells, goal):
    z = (cells - mu) / sd  # --unit: the direction (what the PC-GWR matches), norm sqrt(C)
    z = z / z.norm(dim=-1, keepdim=True).clamp(min=1e-6) * C**0.5 if a.unit else z.clamp(-5, 5)
    return torch.cat([z, F.one_hot(goal, n_nodes).float()], -1)


class Duel(nn.Module):
    def __init__(self, n_in):
        super().__init__()
        self.body = nn.Sequential(nn.Linear(n_in, 128), nn.ReLU(), nn.Linear(128, 128), nn.ReLU())
        self.v = nn.Linear(128, 1)
        self.a = nn.Linear(128, 8)

    def forward(self, x):
        h = self.body(x)
        adv = self.a(h)
        return self.v(h) + adv - adv.mean(-1, keepdim=True)


class Heads(nn.Module):
    def __init__(self):
        super().__init__()
        H = a.hidden
        self.body = nn.Sequential(nn.Linear(C, H), nn.ReLU(), nn.Linear(H, H), nn.ReLU())
        self.out = nn.Linear(H, 8 * n_nodes)

    def forward(self, x):
        q = self.out(self.body(x[:, :C])).reshape(-1, n_nodes, 8)
        return (q * x[:, C:, None]).sum(1)


n_in = C + n_nodes
H_ = a.hidden
net = (
    Heads()
    if a.heads
    else Duel(n_in)
    if a.dueling
    else nn.Sequential(
        nn.Linear(n_in, H_), nn.ReLU(), nn.Linear(H_, H_), nn.ReLU(), nn.Linear(H_, 8)
    )
    if True
    else nn.Sequential(
        nn.Linear(n_in, 128), nn.ReLU(), nn.Linear(128, 128), nn.ReLU(), nn.Linear(128, 8)
    )
)
tgt = copy.deepcopy(net)
opt = torch.optim.Adam(net.parameters(), lr=a.lr)
N = a.buffer
buf = {
    "x": torch.zeros(N, n_in),
    "a": torch.zeros(N, dtype=torch.long),
    "r": torch.zeros(N),
    "x2": torch.zeros(N, n_in),
    "disc": torch.zeros(N),
}
ptr = 0
size = 0


def store(x, act, r, x2, disc):
    global ptr, size
    n = len(x)
    idx = (ptr + torch.arange(n)) % N
    buf["x"][idx] = x
    buf["a"][idx] = act
    buf["r"][idx] = r
    buf["x2"][idx] = x2
    buf["disc"][idx] = disc
    ptr = (ptr + n) % N
    size = min(N, size + n)


gamma = 0.99
B = a.B
pos, hk, goal = sample_start(B)
ostep = torch.zeros(B, dtype=torch.long)
ez_left = torch.zeros(B, dtype=torch.long)
ez_act = torch.zeros(B, dtype=torch.long)
zp = torch.arange(1, a.ez + 1).float() ** -2
zp /= zp.sum()
# n-step: per-robot queue of last n (x, act, r)
hist = []
credit = 0.0
updates = 0
total_iters = a.steps // B


def macro_step(pos, hk, act, goal, node0, limit):
    """Repeat ``act`` up to ``limit`` steps per robot, stopping at a collision or a node change.
    Returns next pos/heading, cells/node there, summed discounted reward towards ``goal``,
    steps taken, collision, and the relabel reward (entering a new node, no collision)."""
    n = len(pos)
    alive = limit > 0
    R = torch.zeros(n)
    disc = torch.ones(n)
    steps = torch.zeros(n, dtype=torch.long)
    col_any = torch.zeros(n, dtype=torch.bool)
    cells_, nodes_n = lookup(pos, hk)
    for _j in range(a.repeat):
        if not alive.any():
            break
        p2, _, col = compass_step(world, pos, act, 0.2, 0.5)
        c2, n2 = lookup(p2, act)
        col = col & alive
        reached = alive & ~col & (n2 == goal)
        r = torch.where(col, -1.0, torch.where(reached, 0.2, a.step_r))
        R = R + alive.float() * disc * r
        disc = torch.where(alive, disc * gamma, disc)
        steps += alive.long()
        moved = alive & ~col
        pos = torch.where(moved[:, None], p2, pos)
        hk = torch.where(moved, act, hk)
        cells_ = torch.where(moved[:, None], c2, cells_)
        nodes_n = torch.where(moved, n2, nodes_n)
        col_any |= col
        alive = alive & ~col & (n2 == node0) & (steps < limit)
    return pos, hk, cells_, nodes_n, R, disc, steps, col_any


@torch.no_grad()
def evaluate(n=512, seed=123):
    g2 = torch.Generator().manual_seed(seed)
    global gen
    old = gen
    gen = g2
    p_, h_, go = sample_start(n)
    gen = old
    alive = torch.ones(n, dtype=torch.bool)
    succ = torch.zeros(n, dtype=torch.bool)
    coll = torch.zeros(n, dtype=torch.bool)
    steps = torch.zeros(n)
    if a.repeat > 1:
        while alive.any():
            cells, n0 = lookup(p_, h_)
            act = net(q_in(cells, go)).argmax(-1)
            lim = torch.where(alive, (100 - steps).long(), 0)
            p_, h_, _, nn_, _, _, k_, col = macro_step(p_, h_, act, go, n0, lim)
            coll |= alive & col
            reached = alive & ~col & (nn_ == go)
            succ |= reached
            steps += k_.float()
            alive &= ~(col | reached) & (steps < 100)
    for _t in range(100 if a.repeat == 1 else 0):
        cells, _ = lookup(p_, h_)
        act = net(q_in(cells, go)).argmax(-1)
        p2, hd, col = compass_step(world, p_, act, 0.2, 0.5)
        h2 = torch.remainder(act, 8)
        _, nn_ = lookup(p2, h2)
        coll |= alive & col
        reached = alive & ~col & (nn_ == go)
        succ |= reached
        steps += alive.float()
        alive &= ~(col | reached)
        p_ = torch.where(alive[:, None], p2, p_)
        h_ = torch.where(alive, h2, h_)
    return (
        succ.float().mean().item(),
        coll.float().mean().item(),
        steps[succ].mean().item() if succ.any() else float("nan"),
    )


t0 = time.time()
log = []
env_steps = 0
if a.herk:
    hb = {
        "c": torch.zeros(B, a.herk, C),
        "a": torch.zeros(B, a.herk, dtype=torch.long),
        "c2": torch.zeros(B, a.herk, C),
        "n2": torch.zeros(B, a.herk, dtype=torch.long),
        "v": torch.zeros(B, a.herk, dtype=torch.bool),
    }
for it in range(total_iters):
    frac = it / total_iters
    eps = max(0.1, 1 - 0.9 * frac / a.eps_frac)
    cells, nodes_ = lookup(pos, hk)
    x = q_in(cells, goal)
    with torch.no_grad():
        greedy = net(x).argmax(-1)
    free_ = ez_left <= 0
    start = free_ & (torch.rand(B) < eps)
    if start.any():
        k = int(start.sum())
        ez_act[start] = torch.randint(8, (k,))
        ez_left[start] = torch.multinomial(zp, k, replacement=True) + 1
    rep = ez_left > 0
    ez_left[rep] -= 1
    act = torch.where(rep, ez_act, greedy)
    if a.repeat > 1:
        lim = (100 - ostep).clamp(min=1)
        p2, h2, cells2, nodes2, r, dsc, k_, col = macro_step(pos, hk, act, goal, nodes_, lim)
        reached = ~col & (nodes2 == goal)
        term = col | reached
        store(x, act, r, q_in(cells2, goal), dsc * (~term).float())
        if a.her:
            ent = ~col & (nodes2 != nodes_) & (nodes2 != goal)
            if ent.any():  # the same steps towards the node entered: +0.2 at the last one
                kk = k_[ent].float()
                rh = a.step_r * (1 - gamma ** (kk - 1)) / (1 - gamma) + gamma ** (kk - 1) * 0.2
                store(
                    q_in(cells[ent], nodes2[ent]),
                    act[ent],
                    rh,
                    q_in(cells2[ent], nodes2[ent]),
                    torch.zeros(int(ent.sum())),
                )
        ostep += k_ - 1
        env_steps += int(k_.sum()) - B
        pos, hk = pos.clone(), hk.clone()
    else:
        p2, _, col = compass_step(world, pos, act, 0.2, 0.5)
        h2 = act.clone()
        cells2, nodes2 = lookup(p2, h2)
        reached = ~col & (nodes2 == goal)
        r = torch.where(
            col, torch.tensor(-1.0), torch.where(reached, torch.tensor(0.2), torch.tensor(a.step_r))
        )
        term = col | reached
        x2 = q_in(cells2, goal)
    if a.repeat > 1:
        pass
    elif a.nstep == 1:
        store(x, act, r, x2, gamma * (~term).float())
    else:
        hist.append((x, act, r, term, x2))
        if len(hist) > a.nstep:
            hist.pop(0)
        # store the n-step transition starting at hist[0] once the history is full
        # simple version: for each start k in hist, accumulate until term or end
        if len(hist) == a.nstep:
            x0_, a0_, _, _, _ = hist[0]
            R = torch.zeros(B)
            disc = torch.ones(B)
            alive = torch.ones(B, dtype=torch.bool)
            xl = hist[0][4].clone()
            for _xk, _ak, rk, tk, x2k in hist:
                R += alive.float() * disc * rk
                xl = torch.where(alive[:, None], x2k, xl)
                disc = torch.where(alive, disc * gamma, disc)
                ended = alive & tk
                disc = torch.where(ended, torch.zeros(B), disc)
                alive &= ~tk
            store(x0_, a0_, R, xl, disc)
    if a.her and a.repeat == 1:
        entered = ~col & (nodes2 != nodes_) & (nodes2 != goal)
        if entered.any():
            xh = q_in(cells[entered], nodes2[entered])
            xh2 = q_in(cells2[entered], nodes2[entered])
            store(
                xh,
                act[entered],
                torch.full((int(entered.sum()),), 0.2),
                xh2,
                torch.zeros(int(entered.sum())),
            )
    if a.herk:  # multi-step hindsight (NavigationTrainer's hindsight=K): newest first
        for key_, v_ in (("c", cells), ("a", act), ("c2", cells2), ("n2", nodes2)):
            hb[key_] = torch.cat([v_[:, None], hb[key_][:, :-1]], 1)
        hb["v"] = torch.cat([torch.ones(B, 1, dtype=torch.bool), hb["v"][:, :-1]], 1)
        entered = ~col & (nodes2 != nodes_) & (nodes2 != goal)
        outside = hb["n2"] != nodes2[:, None]
        outside[:, 0] = True
        seg = entered[:, None] & hb["v"] & outside.cumprod(1).bool()
        ii, kk = seg.nonzero(as_tuple=True)
        if len(ii):
            gh = nodes2[ii]
            first = kk == 0
            store(
                q_in(hb["c"][ii, kk], gh),
                hb["a"][ii, kk],
                torch.where(first, 0.2, a.step_r),
                q_in(hb["c2"][ii, kk], gh),
                gamma * (~first).float(),
            )
    ostep += 1
    env_steps += B
    timeout = ostep >= 100
    if a.herk:
        hb["v"][term | timeout] = False
    reset = term | timeout
    pos = torch.where(col[:, None], pos, p2)
    hk = torch.where(col, hk, h2)
    if reset.any():
        k = int(reset.sum())
        pn, hn, gn = sample_start(k)
        pos[reset] = pn
        hk[reset] = hn
        goal[reset] = gn
        ostep[reset] = 0
        ez_left[reset] = 0
        if a.nstep > 1:  # break the n-step chains of reset robots (mark them terminated)
            hist = [(xk, ak, rk, tk | reset, x2k) for (xk, ak, rk, tk, x2k) in hist]
    if size >= a.batch:
        credit += a.ratio * B / a.batch
        while credit >= 1:
            credit -= 1
            idx = torch.randint(size, (a.batch,))
            xb, ab, rb, x2b, db = (buf[k][idx] for k in ("x", "a", "r", "x2", "disc"))
            with torch.no_grad():
                a2 = net(x2b).argmax(-1)
                y = rb + db * tgt(x2b).gather(1, a2[:, None])[:, 0]
            q = net(xb).gather(1, ab[:, None])[:, 0]
            loss = F.mse_loss(q, y)
            opt.zero_grad()
            loss.backward()
            opt.step()
            updates += 1
            if updates % a.C == 0:
                tgt.load_state_dict(net.state_dict())
    if it % max(1, total_iters // 10) == 0 or it == total_iters - 1:
        s, c_, L = evaluate()
        row = dict(
            steps=it * B,
            env_steps=env_steps,
            eps=round(eps, 2),
            succ=round(s, 3),
            coll=round(c_, 3),
            len=round(L, 1),
            updates=updates,
            loss=round(float(loss), 5) if size >= a.batch else None,
            t=round(time.time() - t0),
        )
        print(json.dumps(row), flush=True)
