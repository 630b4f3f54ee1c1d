"""The socially-aware encoder-decoder of the paper (Section II.C, Figure 5, eqs. 18-25).

TrajectoryFormer (eq. 18) -> V2V cross-attention for every ordered pair src != dst with queries
from src and keys/values from dst (eq. 19) -> MapFormer + V2M cross-attention, V2V queries the
map embeddings of src (eq. 20) -> pair features F_{src->dst} = concat(V2V, V2M) (eqs. 21-22) ->
two Transformer decoders for C and for B_ego / B_surr over the horizon (eqs. 23-24) and the
reaction decoder whose queries are the planned ego controls, ending in an M-mode Gaussian
mixture over U_surr (Section II.C.3).

Block placement (models/README.md): the block at row i, column j of C (or B) is the effect of
vehicle j on vehicle i, and is decoded from F_{j->i}.

Inputs are in raw physical units (models/README.md); normalisation is inside the network.
Masks: inputs of masked vehicles and of invalid history steps are replaced by zeros with
torch.where at the entrance (NaN-safe), and every attention over vehicles or pairs ignores
masked ones, so a masked slot's input values cannot change any output.
"""

from dataclasses import asdict, dataclass
import math
from typing import NamedTuple

import torch
from torch import nn

from . import contract as K

NEG = -1.0e9  # additive attention bias for ignored keys (finite: an all-ignored row stays finite)


@dataclass
class ModelConfig:
    """Width/depth and output bounds. All bounds are in the output units of models/README.md."""

    d_model: int = 32
    heads: int = 4
    ffn_mult: int = 2
    traj_layers: int = 2
    v2v_layers: int = 1
    v2m_layers: int = 1
    dec_layers: int = 1
    pair_pool: int = 4  # history steps pooled into one token for the pairwise stage (Th % pool == 0)
    horizon_chunk: int = 5  # horizon steps decoded per C/B query token (N_max % chunk == 0)
    horizon_max: int = K.HORIZON_STEPS
    modes: int = K.NUM_MODES
    c_max: float = 0.5  # 1/s (times row unit / column unit), |C entries| < c_max
    b_max: float = 0.5  # |learned B entries| < b_max
    mu_a_max: float = 5.0  # m/s^2, |mean acceleration| < mu_a_max
    mu_steer_max: float = 0.2  # rad, |mean steering| < mu_steer_max
    sigma_min: tuple = (0.05, 0.002)  # (m/s^2, rad), sigma > sigma_min
    init_gain: float = 0.01  # scale of the output layers' initial weights
    # s; > 0: each neighbour's mean acceleration starts from its present one (traj feature `a` at
    # t, clipped to 0.95 mu_a_max) and decays as exp(-t_k / tau) unless the reaction head moves it;
    # 0: the head's output alone (starts from zero, the models before 2026-12-21)
    accel_prior_tau_s: float = 0.0

    def to_dict(self):
        d = asdict(self)
        d["sigma_min"] = list(self.sigma_min)
        return d

    @staticmethod
    def from_dict(d):
        d = dict(d)
        d["sigma_min"] = tuple(d["sigma_min"])
        return ModelConfig(**d)


PRESETS = {
    "tiny": dict(d_model=16, heads=2, traj_layers=1, v2v_layers=1, v2m_layers=1, dec_layers=1),
    "default": dict(),
    "paper": dict(d_model=64, heads=4, traj_layers=2, v2v_layers=2, v2m_layers=2, dec_layers=2),
}

TRAJ_SCALE = (1 / 50.0, 1 / 5.0, 1 / 30.0, 1 / 0.1, 1 / 3.0, 1.0)
MAP_SCALE = (1 / 100.0, 1 / 5.0, 1.0, 1 / 200.0, 1.0)
U_EGO_SCALE = (1 / 3.0, 1 / 0.1)


def ordered_pairs():
    """The 42 ordered pairs (src, dst), src != dst, in row-major order of the C block (dst, src)."""
    return [(j, i) for i in range(K.NUM_VEHICLES) for j in range(K.NUM_VEHICLES) if i != j]


class Attention(nn.Module):
    def __init__(self, d, heads):
        super().__init__()
        assert d % heads == 0
        self.h = heads
        self.q = nn.Linear(d, d)
        self.k = nn.Linear(d, d)
        self.v = nn.Linear(d, d)
        self.o = nn.Linear(d, d)

    def forward(self, q, kv, bias):
        """q [G, Lq, d], kv [G, Lk, d], bias broadcastable to [G, 1, Lq, Lk] (0 or NEG)."""
        g, lq, d = q.shape
        lk = kv.shape[1]
        dh = d // self.h
        qh = self.q(q).reshape(g, lq, self.h, dh).transpose(1, 2)
        kh = self.k(kv).reshape(g, lk, self.h, dh).transpose(1, 2)
        vh = self.v(kv).reshape(g, lk, self.h, dh).transpose(1, 2)
        scores = qh @ kh.transpose(-1, -2) * (1.0 / math.sqrt(dh)) + bias
        w = torch.softmax(scores, dim=-1)
        out = (w @ vh).transpose(1, 2).reshape(g, lq, d)
        return self.o(out)


class Block(nn.Module):
    """Pre-norm attention block: x + Attn(LN x, LN kv) then x + FFN(LN x). kv=None: self-attention."""

    def __init__(self, d, heads, ffn_mult):
        super().__init__()
        self.ln_q = nn.LayerNorm(d)
        self.ln_kv = nn.LayerNorm(d)
        self.attn = Attention(d, heads)
        self.ln_f = nn.LayerNorm(d)
        self.ffn = nn.Sequential(nn.Linear(d, ffn_mult * d), nn.GELU(), nn.Linear(ffn_mult * d, d))

    def forward(self, x, kv, bias):
        xq = self.ln_q(x)
        xkv = xq if kv is None else self.ln_kv(kv)
        x = x + self.attn(xq, xkv, bias)
        return x + self.ffn(self.ln_f(x))


class DecoderLayer(nn.Module):
    """Transformer decoder layer: self-attention over queries, cross-attention to memory, FFN."""

    def __init__(self, d, heads, ffn_mult):
        super().__init__()
        self.self_block = Block(d, heads, ffn_mult)
        self.cross_block = Block(d, heads, ffn_mult)

    def forward(self, x, self_bias, memory, memory_bias):
        x = self.self_block(x, None, self_bias)
        return self.cross_block(x, memory, memory_bias)


def mlp(i, d):
    return nn.Sequential(nn.Linear(i, d), nn.GELU(), nn.Linear(d, d))


def key_bias(valid):
    """[G, Lk] bool -> additive bias [G, 1, 1, Lk]."""
    return torch.where(valid, 0.0, NEG)[:, None, None, :]


class SociallyAwareEncoderDecoder(nn.Module):
    """(traj, map, mask, u_ego) -> (C, B_ego, B_surr, mu, sigma, prob), shapes in models/README.md."""

    def __init__(self, cfg: ModelConfig = ModelConfig()):
        super().__init__()
        self.cfg = cfg
        d, h, f = cfg.d_model, cfg.heads, cfg.ffn_mult
        th, nmax = K.HISTORY_STEPS, cfg.horizon_max
        assert th % cfg.pair_pool == 0 and nmax % cfg.horizon_chunk == 0
        self.register_buffer("traj_scale", torch.tensor(TRAJ_SCALE), persistent=False)
        self.register_buffer("map_scale", torch.tensor(MAP_SCALE), persistent=False)
        self.register_buffer("u_scale", torch.tensor(U_EGO_SCALE), persistent=False)
        pairs = ordered_pairs()
        self.register_buffer("src_idx", torch.tensor([p[0] for p in pairs]), persistent=False)
        self.register_buffer("dst_idx", torch.tensor([p[1] for p in pairs]), persistent=False)
        # Constant 0/1 placement matrices: pair p = (src j, dst i) -> block (i, j).
        nv = K.NUM_VEHICLES
        place_c = torch.zeros(nv * nv, len(pairs))
        place_b_ego = torch.zeros(nv, len(pairs))
        place_b_surr = torch.zeros(nv * nv, len(pairs))
        for p, (j, i) in enumerate(pairs):
            place_c[i * nv + j, p] = 1.0
            if j == 0:
                place_b_ego[i, p] = 1.0
            else:
                place_b_surr[i * nv + j, p] = 1.0
        self.register_buffer("place_c", place_c, persistent=False)
        self.register_buffer("place_b_ego", place_b_ego, persistent=False)
        self.register_buffer("place_b_surr", place_b_surr, persistent=False)
        self.register_buffer("sigma_min", torch.tensor(cfg.sigma_min), persistent=False)
        self.register_buffer("mu_max", torch.tensor([cfg.mu_a_max, cfg.mu_steer_max]), persistent=False)

        self.traj_embed = mlp(K.TRAJ_DIM, d)
        self.time_embed = nn.Parameter(torch.randn(th, d) * 0.1)
        self.traj_former = nn.ModuleList([Block(d, h, f) for _ in range(cfg.traj_layers)])
        self.v2v = nn.ModuleList([Block(d, h, f) for _ in range(cfg.v2v_layers)])
        self.map_embed = mlp(K.MAP_DIM, d)
        self.map_pos = nn.Parameter(torch.randn(3 * 10, d) * 0.1)
        self.v2m = nn.ModuleList([Block(d, h, f) for _ in range(cfg.v2m_layers)])
        self.fuse = nn.Linear(2 * d, d)
        nq = nmax // cfg.horizon_chunk
        self.c_queries = nn.Parameter(torch.randn(nq, d) * 0.1)
        self.b_queries = nn.Parameter(torch.randn(nq, d) * 0.1)
        self.c_decoder = nn.ModuleList([DecoderLayer(d, h, f) for _ in range(cfg.dec_layers)])
        self.b_decoder = nn.ModuleList([DecoderLayer(d, h, f) for _ in range(cfg.dec_layers)])
        self.c_head = nn.Linear(d, cfg.horizon_chunk * 16)
        self.b_head = nn.Linear(d, cfg.horizon_chunk * 8)
        self.u_embed = mlp(K.CONTROL_DIM, d)
        self.horizon_embed = nn.Parameter(torch.randn(nmax, d) * 0.1)
        self.r_decoder = nn.ModuleList([DecoderLayer(d, h, f) for _ in range(cfg.dec_layers)])
        self.r_head = nn.Linear(d, cfg.modes * K.NUM_SURR * 4)
        self.p_head = nn.Linear(d, cfg.modes)
        self.register_buffer("causal", torch.where(torch.tril(torch.ones(nmax, nmax, dtype=torch.bool)), 0.0, NEG),
                             persistent=False)
        for head in (self.c_head, self.b_head, self.r_head, self.p_head):
            nn.init.normal_(head.weight, std=cfg.init_gain / math.sqrt(d))
            nn.init.zeros_(head.bias)

    def forward(self, traj, map, mask, u_ego):
        """Scenes and plans paired one to one (batch b: scene b with plan b)."""
        enc = self.encode(traj, map, mask, u_ego.shape[1])
        return (enc.C, enc.B_ego, enc.B_surr) + self.react(enc, u_ego)

    def encode(self, traj, map, mask, n: int) -> "Encoding":
        """Everything that depends on the scenes only, not on the ego's plan: the social blocks
        C, B_ego, B_surr for n steps and the pair latents the reaction decoder attends to."""
        cfg = self.cfg
        bsz = traj.shape[0]
        nv, th, d = K.NUM_VEHICLES, K.HISTORY_STEPS, cfg.d_model
        npairs = len(ordered_pairs())
        pool = cfg.pair_pool
        tp = th // pool

        # --- TrajectoryFormer, eq. 18 ---
        step_valid = (traj[..., 5] > 0.5) & mask[:, :, None]  # [B, 7, Th]
        x = torch.where(step_valid[..., None], traj, 0.0) * self.traj_scale
        e = self.traj_embed(x) + self.time_embed  # [B, 7, Th, d]
        e = e.reshape(bsz * nv, th, d)
        sv = step_valid.reshape(bsz * nv, th)
        for blk in self.traj_former:
            e = blk(e, None, key_bias(sv))
        # Pool Th steps into Th/pool tokens (mean over valid steps of each window).
        w = sv.reshape(bsz * nv, tp, pool).to(e.dtype)
        e = (e.reshape(bsz * nv, tp, pool, d) * w[..., None]).sum(2) / w.sum(2).clamp(min=1.0)[..., None]
        tok_valid = w.sum(2) > 0  # [B*7, tp]
        e = e.reshape(bsz, nv, tp, d)
        tok_valid = tok_valid.reshape(bsz, nv, tp)

        # --- V2V social interaction encoder, eq. 19: queries from src, keys/values from dst ---
        q = e[:, self.src_idx].reshape(bsz * npairs, tp, d)
        kv = e[:, self.dst_idx].reshape(bsz * npairs, tp, d)
        kv_valid = tok_valid[:, self.dst_idx].reshape(bsz * npairs, tp)
        for blk in self.v2v:
            q = blk(q, kv, key_bias(kv_valid))
        v2v = q

        # --- MapFormer + V2M encoder, eq. 20: V2V queries the map embeddings of src ---
        m = torch.where(mask[:, :, None, None, None], map, 0.0) * self.map_scale
        me = self.map_embed(m.reshape(bsz, nv, 30, K.MAP_DIM)) + self.map_pos  # [B, 7, 30, d]
        mkv = me[:, self.src_idx].reshape(bsz * npairs, 30, d)
        zero_bias = torch.zeros(1, 1, 1, 1, dtype=e.dtype, device=e.device)
        v2m = v2v
        for blk in self.v2m:
            v2m = blk(v2m, mkv, zero_bias)

        # --- latent, eqs. 21-22 ---
        feat = self.fuse(torch.cat([v2v, v2m], dim=-1))  # [B*42, tp, d]
        src_valid = tok_valid[:, self.src_idx].reshape(bsz * npairs, tp)
        pair_valid = mask[:, self.src_idx] & mask[:, self.dst_idx]  # [B, 42]

        # --- C and B decoders, eqs. 23-24 (all N_max steps, then sliced to n) ---
        mem_bias = key_bias(src_valid)
        nq = cfg.horizon_max // cfg.horizon_chunk
        cq = self.c_queries.expand(bsz * npairs, nq, d)
        bq = self.b_queries.expand(bsz * npairs, nq, d)
        for layer in self.c_decoder:
            cq = layer(cq, zero_bias, feat, mem_bias)
        for layer in self.b_decoder:
            bq = layer(bq, zero_bias, feat, mem_bias)
        c_pairs = cfg.c_max * torch.tanh(self.c_head(cq))  # [B*42, nq, chunk*16]
        b_pairs = cfg.b_max * torch.tanh(self.b_head(bq))
        c_pairs = c_pairs.reshape(bsz, npairs, cfg.horizon_max * 16)[:, :, : n * 16]
        b_pairs = b_pairs.reshape(bsz, npairs, cfg.horizon_max * 8)[:, :, : n * 8]
        pv = pair_valid.to(e.dtype)[:, :, None]
        c_pairs = c_pairs * pv
        b_pairs = b_pairs * pv
        C = (self.place_c @ c_pairs).reshape(bsz, nv, nv, n, 4, 4).permute(0, 3, 1, 2, 4, 5)
        B_ego = (self.place_b_ego @ b_pairs).reshape(bsz, nv, n, 4, 2).permute(0, 2, 1, 3, 4)
        B_surr = (self.place_b_surr @ b_pairs).reshape(bsz, nv, nv, n, 4, 2).permute(0, 3, 1, 2, 4, 5)

        # --- the pair latents of the reaction decoder (mean over each pair's valid tokens) ---
        z = (feat.reshape(bsz, npairs, tp, d) * src_valid.reshape(bsz, npairs, tp, 1).to(e.dtype)).sum(2)
        z = z / src_valid.reshape(bsz, npairs, tp).sum(2).clamp(min=1).to(e.dtype)[..., None]  # [B, 42, d]
        a_now = torch.where(mask[:, 1:], traj[:, 1:, -1, 4], 0.0)  # [B, 6] m/s^2, present SV accelerations
        return Encoding(C, B_ego, B_surr, z, pair_valid, mask, a_now)

    def react(self, enc: "Encoding", u_ego):
        """The reaction decoder: queries are the planned ego controls `u_ego [B, n, 2]`, keys the
        scenes' pair latents `enc` (one scene per plan). Returns (mu, sigma, prob)."""
        cfg = self.cfg
        bsz, n = u_ego.shape[0], u_ego.shape[1]
        z, pair_valid, mask = enc.z, enc.pair_valid, enc.mask
        any_pair = pair_valid.any(dim=1).to(z.dtype)  # [B]
        rq = self.u_embed(u_ego * self.u_scale) + self.horizon_embed[:n]  # [B, n, d]
        causal = self.causal[:n, :n]
        z_bias = key_bias(pair_valid)
        for layer in self.r_decoder:
            # Cross-attention contributes only where some pair exists (NaN-free, mask-exact).
            h = layer.self_block(rq, None, causal)
            h2 = layer.cross_block.attn(layer.cross_block.ln_q(h), layer.cross_block.ln_kv(z), z_bias)
            h = h + h2 * any_pair[:, None, None]
            rq = h + layer.cross_block.ffn(layer.cross_block.ln_f(h))
        r = self.r_head(rq).reshape(bsz, n, cfg.modes, K.NUM_SURR, 4).permute(0, 2, 1, 3, 4)  # [B, M, n, 6, 4]
        sv_mask = mask[:, None, None, 1:, None]  # [B, 1, 1, 6, 1]
        pre = r[..., 0:2]
        if cfg.accel_prior_tau_s > 0.0:
            # The head's output is added to the prior before the bound: at zero output the mean
            # acceleration is the decaying present one (atanh of the prior in units of the bound).
            t = (torch.arange(n, dtype=r.dtype, device=r.device) + 1.0) * K.DT  # [n] s
            decay = torch.exp(-t / cfg.accel_prior_tau_s)[None, None, :, None]  # [1, 1, n, 1]
            a0 = torch.clamp(enc.a_now / cfg.mu_a_max, -0.95, 0.95)[:, None, None, :] * decay  # [B, 1, n, 6]
            pre = torch.stack([pre[..., 0] + torch.atanh(a0), pre[..., 1]], dim=-1)
        mu = torch.where(sv_mask, self.mu_max * torch.tanh(pre), 0.0)
        sigma = torch.where(sv_mask, self.sigma_min + nn.functional.softplus(r[..., 2:4] - 2.0), 1.0)
        prob = torch.softmax(self.p_head(rq.mean(dim=1)), dim=-1)
        return mu, sigma, prob


class Encoding(NamedTuple):
    """The plan-independent part of a forward pass ([S, ...] for S scenes)."""

    C: torch.Tensor  # [S, n, 7, 7, 4, 4]
    B_ego: torch.Tensor  # [S, n, 7, 4, 2]
    B_surr: torch.Tensor  # [S, n, 7, 7, 4, 2]
    z: torch.Tensor  # [S, 42, d] pair latents
    pair_valid: torch.Tensor  # [S, 42] bool
    mask: torch.Tensor  # [S, 7] bool
    a_now: torch.Tensor  # [S, 6] m/s^2, the neighbours' present accelerations (0 where absent)

    def shared_by(self, plans: int) -> "Encoding":
        """One scene's encoding ([1, ...]) repeated for `plans` plans (a view, no copy)."""
        return Encoding(*(t.expand(plans, *t.shape[1:]) for t in self))


class SharedSceneGraph(nn.Module):
    """The exported graph (models/README.md section 3): one scene (`traj [1,7,20,6]`, `map`,
    `mask` with leading dim 1) and `u_ego [B, n, 2]` for B candidate plans. The scene is
    encoded once, every plan only runs the reaction decoder; outputs have leading dim B and equal
    `forward` on the scene repeated B times."""

    def __init__(self, model: SociallyAwareEncoderDecoder):
        super().__init__()
        self.model = model
        self.cfg = model.cfg

    def forward(self, traj, map, mask, u_ego):
        enc = self.model.encode(traj, map, mask, u_ego.shape[1]).shared_by(u_ego.shape[0])
        return (enc.C, enc.B_ego, enc.B_surr) + self.model.react(enc, u_ego)


def build(preset: str = "default", **overrides) -> SociallyAwareEncoderDecoder:
    params = dict(PRESETS[preset])
    params.update(overrides)
    return SociallyAwareEncoderDecoder(ModelConfig(**params))
