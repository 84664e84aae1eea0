"""The program VAE: recurrent encoder to a Gaussian latent, recurrent token+parameter decoder."""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import asdict, dataclass
from typing import NamedTuple

import numpy as np
import torch
from torch import nn
from torch.nn import functional as F

from leaps_mj.dsl.ast import Program
from leaps_mj.dsl.grammar import DONE, BatchGrammar, GrammarConfig, GrammarState
from leaps_mj.dsl.tokens import HAS_PARAM, VOCAB_SIZE, Tok
from leaps_mj.vae.data import (
    T_HAS_PARAM,
    Decoded,
    TokenBatch,
    encode_programs,
    index,
    raw_to_unit,
    to_programs,
    unit_to_value,
    value_to_unit,
)


@dataclass(frozen=True)
class VAEConfig:
    """Shape of the model; a checkpoint only loads into a model of the same config."""

    latent_dim: int = 64
    """Size of z (HPRL found 64 better than LEAPS's 256)."""
    embed_dim: int = 32
    """Token embedding size (encoder and decoder each have their own)."""
    hidden_dim: int = 128
    """GRU hidden size of the encoder (per direction) and of the decoder."""
    max_tokens: int = 64
    """Longest program (without EOS) it reads and writes; a decode has max_tokens + 1 steps."""
    position_dim: int = 16
    """Size of the position embedding read by the encoder and the decoder at each step (0: none)."""
    slot_dim: int = 8
    """Position-addressed paths between z and the sequence (0: none): the encoder also reads a
    slot_dim projection of its outputs at every position, flattened, and the decoder also reads,
    at step t, slot t of a linear map of z. They let position t find its token in z directly
    instead of through the recurrence alone."""
    vocab_size: int = VOCAB_SIZE
    """Token ids the model reads and writes: the language's first ones (the vocabulary,
    ``leaps_mj.dsl.tokens.VOCAB_SIZE``, which leaves out the probes)."""

    def to_dict(self) -> dict:
        return asdict(self)


class Posterior(NamedTuple):
    mu: torch.Tensor  # (B, D)
    logvar: torch.Tensor  # (B, D)


class VAEOutput(NamedTuple):
    """Teacher-forced outputs; position t predicts target token t (and its parameter)."""

    logits: torch.Tensor  # (B, T, V)
    param_raw: torch.Tensor  # (B, T, V): one raw parameter per candidate token
    posterior: Posterior
    z: torch.Tensor  # (B, D)


class ProgramVAE(nn.Module):
    """Encoder: two GRUs (forward, backward) over (token, parameter, position) -> mu, logvar, read
    from their final states, the mean and max of their outputs, and a small per-position
    projection of the outputs (``slot_dim``). Decoder: a GRU fed the previous token, its
    parameter, z, the position and slot t of a linear map of z; it emits token logits and a raw
    parameter for the emitted token, mapped into the token's range by the DSL's sigmoid/tanh maps.

    Public use (what later stages call)::

        vae = load_vae()                        # the shipped weights
        z = vae.encode(programs)                # (B, D) posterior means
        programs = vae.decode(z)                # greedy, grammar-masked: always valid
    """

    def __init__(self, config: VAEConfig | None = None) -> None:
        super().__init__()
        self.config = c = config or VAEConfig()
        v, e, h, d = c.vocab_size, c.embed_dim, c.hidden_dim, c.latent_dim
        self.enc_embed = nn.Embedding(v, e)
        # Two one-way GRUs rather than a packed bidirectional one: on CPU the backward pass of a
        # packed GRU zero-fills a whole-sequence gradient at every time step (quadratic in T).
        p = c.position_dim
        self.enc_pos_embed = nn.Embedding(c.max_tokens + 1, p) if p else None
        self.enc_fwd = nn.GRU(e + 1 + p, h, batch_first=True)
        self.enc_bwd = nn.GRU(e + 1 + p, h, batch_first=True)
        # From the final states of both directions and the mean and max over all positions of
        # the outputs (every position gets a short gradient path to z).
        s, n_pos = c.slot_dim, c.max_tokens + 1
        self.enc_slot = nn.Linear(2 * h, s) if s else None
        self.to_posterior = nn.Linear(6 * h + n_pos * s, 2 * d)
        self.dec_embed = nn.Embedding(v + 1, e)  # index v = start of sequence
        self.z_to_h = nn.Linear(d, h)
        self.pos_embed = nn.Embedding(c.max_tokens + 1, p) if p else None
        self.z_to_slots = nn.Linear(d, n_pos * s) if s else None
        self.decoder = nn.GRU(e + 1 + d + p + s, h, batch_first=True)
        self.token_head = nn.Linear(h, v)
        self.param_head = nn.Sequential(nn.Linear(h + e, h), nn.Tanh(), nn.Linear(h, v))
        self.out_embed = nn.Embedding(v, e)  # the emitted token, for the parameter head

    @property
    def bos(self) -> int:
        return self.config.vocab_size

    # --- tensors ----------------------------------------------------------------------------

    def posterior(self, batch: TokenBatch) -> Posterior:
        dev = self.to_posterior.weight.device
        ids = batch.ids.to(dev)
        unit = value_to_unit(ids, batch.params.to(dev))  # (B, T)
        b, t_len = ids.shape
        parts = [self.enc_embed(ids), 2.0 * unit.unsqueeze(-1) - 1.0]
        if self.enc_pos_embed is not None:
            parts.append(self.enc_pos_embed.weight[:t_len].unsqueeze(0).expand(b, -1, -1))
        x = torch.cat(parts, -1)  # (B, T, e+1+p)
        lengths = batch.lengths.to(dev)  # (B,)
        t = torch.arange(t_len, device=dev)[None, :]  # (1, T)
        # Each sequence reversed within its own length (padding stays at the end), so a plain
        # forward GRU over it is the backward direction; both read their state at length - 1.
        rev = torch.where(t < lengths[:, None], lengths[:, None] - 1 - t, t)  # (B, T)
        x_rev = x.gather(1, rev.unsqueeze(-1).expand_as(x))  # (B, T, e+1+p)
        rows, last = torch.arange(b, device=dev), lengths - 1
        out_fwd = self.enc_fwd(x)[0]  # (B, T, h)
        out_bwd = self.enc_bwd(x_rev)[0]  # (B, T, h), reversed order
        h_fwd, h_bwd = out_fwd[rows, last], out_bwd[rows, last]  # (B, h)
        out_bwd = out_bwd.gather(1, rev.unsqueeze(-1).expand_as(out_bwd))  # reading order
        out = torch.cat([out_fwd, out_bwd], -1)  # (B, T, 2h)
        valid = (t < lengths[:, None]).unsqueeze(-1)  # (B, T, 1)
        mean = (out * valid).sum(1) / lengths[:, None]  # (B, 2h)
        peak = out.masked_fill(~valid, -2.0).amax(1)  # (B, 2h); GRU outputs lie in (-1, 1)
        feats = [h_fwd, h_bwd, mean, peak]
        if self.enc_slot is not None:
            slots = self.enc_slot(out) * valid  # (B, T, s)
            n_pos = self.config.max_tokens + 1
            slots = nn.functional.pad(slots, (0, 0, 0, n_pos - t_len))  # (B, n_pos, s)
            feats.append(slots.flatten(1))  # (B, n_pos * s)
        stats = self.to_posterior(torch.cat(feats, -1))  # (B, 2d)
        mu, logvar = stats.chunk(2, -1)
        return Posterior(mu, logvar.clamp(-12.0, 6.0))

    def _decoder_inputs(
        self, prev_ids: torch.Tensor, prev_unit: torch.Tensor, z: torch.Tensor
    ) -> torch.Tensor:
        t = prev_ids.shape[1]
        z_rep = z.unsqueeze(1).expand(-1, t, -1)  # (B, T, d)
        parts = [self.dec_embed(prev_ids), 2.0 * prev_unit.unsqueeze(-1) - 1.0, z_rep]
        if self.pos_embed is not None:
            pos = self.pos_embed.weight[:t].unsqueeze(0).expand(len(z), -1, -1)  # (B, T, p)
            parts.append(pos)
        if self.z_to_slots is not None:
            parts.append(self._slots(z)[:, :t])  # (B, T, s)
        return torch.cat(parts, -1)  # (B, T, e+1+d+p+s)

    def _slots(self, z: torch.Tensor) -> torch.Tensor:
        return self.z_to_slots(z).view(len(z), self.config.max_tokens + 1, -1)  # (B, n_pos, s)

    def _param_raw(self, out: torch.Tensor, tok: torch.Tensor) -> torch.Tensor:
        """Raw parameter for token ``tok`` at each position: out (..., h), tok (...) -> (..., V)."""
        return self.param_head(torch.cat([out, self.out_embed(tok)], -1))

    def forward(self, batch: TokenBatch, sample: bool = True, generator=None) -> VAEOutput:
        """Teacher-forced pass. ``sample``: z = mu + sigma * eps (training), else z = mu."""
        dev = self.to_posterior.weight.device
        post = self.posterior(batch)
        if sample:
            eps = torch.randn(post.mu.shape, generator=generator, device=dev)
            z = post.mu + torch.exp(0.5 * post.logvar) * eps  # (B, d)
        else:
            z = post.mu
        ids = batch.ids.to(dev)  # (B, T)
        unit = value_to_unit(ids, batch.params.to(dev))  # (B, T)
        prev_ids = torch.cat([torch.full_like(ids[:, :1], self.bos), ids[:, :-1]], 1)
        prev_unit = torch.cat([torch.zeros_like(unit[:, :1]), unit[:, :-1]], 1)
        h0 = torch.tanh(self.z_to_h(z)).unsqueeze(0)  # (1, B, h)
        out, _ = self.decoder(self._decoder_inputs(prev_ids, prev_unit, z), h0)  # (B, T, h)
        logits = self.token_head(out)  # (B, T, V)
        # The parameter head sees the target token (teacher forcing), as it sees the chosen
        # token when decoding.
        param_raw = self._param_raw(out, ids)  # (B, T, V)
        return VAEOutput(logits, param_raw, post, z)

    @torch.no_grad()
    def decode_tokens(
        self,
        z: torch.Tensor | np.ndarray,
        *,
        mask: bool = True,
        greedy: bool = True,
        temperature: float = 1.0,
        rng: np.random.Generator | None = None,
        max_tokens: int | None = None,
        forbid: Sequence[int] = (),
    ) -> Decoded:
        """Decodes latents (B, D) token by token.

        Args:
            z: Latent vectors.
            mask: Forbid tokens the grammar does not allow (and keep the length budget), so every
                row is a valid program ending in EOS. Without it the raw argmax/sample is kept;
                read it with the lenient parser.
            greedy: Argmax; else sample from softmax(logits / temperature) with ``rng``.
            temperature: Softmax temperature when sampling.
            rng: Generator for sampling (required when ``greedy`` is False).
            max_tokens: Shorter budget than the model's (None: the model's).
            forbid: Statement tokens never to emit (e.g. WHILE: IF/ELSE control laws only), with
                the mask; MOVE and TURN can not be forbidden (a block must be able to close).
        """
        if any(int(t) in (Tok.MOVE, Tok.TURN, Tok.END, Tok.EOS) for t in forbid):
            raise ValueError("only WHILE, IF, ELSE, NOT or conditions can be forbidden")
        if not greedy and rng is None:
            raise ValueError("sampling needs an rng (np.random.Generator)")
        dev = self.to_posterior.weight.device
        z = torch.as_tensor(z, dtype=torch.float32, device=dev)
        b = z.shape[0]
        budget = (
            self.config.max_tokens
            if max_tokens is None
            else min(max_tokens, self.config.max_tokens)
        )
        grammar = BatchGrammar(GrammarConfig(max_tokens=budget, vocab_size=self.config.vocab_size))
        state = grammar.initial(b)
        ids_out = np.zeros((b, grammar.steps), np.int64)  # PAD after the end
        params_out = np.zeros((b, grammar.steps), np.float32)
        rows = np.arange(b)  # rows of the output still being decoded
        step = _DecoderStep(self, z)
        h = torch.tanh(self.z_to_h(z))  # (B, h)
        prev = torch.full((b,), self.bos, dtype=torch.long, device=dev)
        prev_unit = torch.zeros(b, device=dev)
        finished = np.zeros(b, bool)  # of the active rows: EOS emitted
        for t in range(grammar.steps):
            h = step.gru(h, prev, prev_unit, t)  # (b', h), b' rows still active
            logits = step.token_logits(h).cpu().numpy()  # (b', V)
            if mask:
                allowed = grammar.mask(state)
                if forbid:
                    allowed = allowed.copy()
                    allowed[:, list(forbid)] = False
                logits = np.where(allowed, logits, -np.inf)
            if greedy:
                tok = logits.argmax(1)
            else:
                gumbel = rng.gumbel(size=logits.shape)
                tok = (logits / max(temperature, 1e-6) + gumbel).argmax(1)
            if not mask:  # the mask itself allows only PAD after EOS
                tok = np.where(finished, Tok.PAD, tok)
            prev = torch.as_tensor(tok, device=dev)
            ids_out[rows, t] = tok
            # The parameter head runs only on the rows whose token carries a parameter.
            prev_unit = torch.zeros(len(tok), device=dev)
            sel = np.flatnonzero(HAS_PARAM[tok])
            if sel.size:
                sel_t = torch.as_tensor(sel, device=dev)
                tok_sel = prev[sel_t]
                unit = raw_to_unit(tok_sel, step.param_raw(h[sel_t], tok_sel))  # (n_sel,)
                prev_unit[sel_t] = unit
                params_out[rows[sel], t] = unit_to_value(tok_sel, unit).cpu().numpy()
            if mask:
                state = grammar.step(state, tok, check=False)
                finished = state.phase == DONE
            else:
                finished = finished | (tok == Tok.EOS)
            if finished.all():
                break
            # Drop finished rows once they are an eighth of the batch: programs end at very
            # different lengths, and compacting at every step would cost more than it saves.
            if finished.sum() * 8 >= len(finished):
                keep = ~finished
                rows, finished = rows[keep], finished[keep]
                state = GrammarState(
                    state.phase[keep], state.depth[keep], state.stack[keep], state.t
                )
                keep_t = torch.as_tensor(keep, device=dev)
                h, prev, prev_unit = h[keep_t], prev[keep_t], prev_unit[keep_t]
                step.keep(keep_t)
        return Decoded(ids_out[:, : t + 1], params_out[:, : t + 1])

    # --- programs ---------------------------------------------------------------------------

    @torch.no_grad()
    def encode(
        self,
        programs: Sequence[Program],
        *,
        sample: bool = False,
        rng: np.random.Generator | None = None,
        batch_size: int = 1024,
    ) -> torch.Tensor:
        """Latents (B, D) of programs: the posterior means, or draws from it with ``rng``."""
        if sample and rng is None:
            raise ValueError("sample=True needs an rng (np.random.Generator)")
        d = self.config.latent_dim
        dev = self.to_posterior.weight.device
        batch = encode_programs(programs, self.config.max_tokens)
        # Batches of similar lengths: less padding for the GRUs to read.
        order = torch.argsort(batch.lengths, stable=True)
        mu = torch.zeros((len(programs), d), device=dev)
        logvar = torch.zeros_like(mu)
        for i in range(0, len(programs), batch_size):
            rows = order[i : i + batch_size]
            post = self.posterior(index(batch, rows))
            mu[rows.to(dev)], logvar[rows.to(dev)] = post.mu, post.logvar
        if not sample:
            return mu
        eps = torch.as_tensor(rng.standard_normal(mu.shape), dtype=torch.float32, device=dev)
        return mu + torch.exp(0.5 * logvar) * eps

    def decode(
        self,
        z: torch.Tensor | np.ndarray,
        *,
        mask: bool = True,
        greedy: bool = True,
        temperature: float = 1.0,
        rng: np.random.Generator | None = None,
        batch_size: int = 4096,
        max_tokens: int | None = None,
        forbid: Sequence[int] = (),
    ) -> list[Program]:
        """Programs from latents (B, D). With the mask (default) every decode is valid and is read
        by the strict parser; without it the lenient parser reads it (never fails).
        ``max_tokens`` shortens the length budget the mask keeps (None: the model's); ``forbid``
        names tokens never emitted (see :meth:`decode_tokens`)."""
        out: list[Program] = []
        for i in range(0, len(z), batch_size):
            dec = self.decode_tokens(
                z[i : i + batch_size],
                mask=mask,
                greedy=greedy,
                temperature=temperature,
                rng=rng,
                max_tokens=max_tokens,
                forbid=forbid,
            )
            out.extend(to_programs(dec, strict=mask))
        return out


class _DecoderStep:
    """One decoder step for a whole batch, with the weights of ``ProgramVAE.decoder`` refolded
    for speed: the token embedding and position parts of the GRU input projection become one
    table lookup, the z part a constant, and the slot and parameter inputs one small matmul; the
    gates are updated in place. It computes the same function as the teacher-forced ``nn.GRU``
    pass (a test checks it)."""

    def __init__(self, model: ProgramVAE, z: torch.Tensor) -> None:
        c = model.config
        e, d, p, s, h = c.embed_dim, c.latent_dim, c.position_dim, c.slot_dim, c.hidden_dim
        n_pos, b, dev = c.max_tokens + 1, len(z), z.device
        gru = model.decoder
        w_ih, w_hh = gru.weight_ih_l0, gru.weight_hh_l0  # (3h, e+1+d+p+s), (3h, h)
        w_emb, w_unit = w_ih[:, :e], w_ih[:, e]
        w_z, w_pos, w_slot = (
            w_ih[:, e + 1 : e + 1 + d],
            w_ih[:, e + 1 + d : e + 1 + d + p],
            w_ih[:, e + 1 + d + p :],
        )
        # The unit input enters as 2u - 1: its -1 goes into the table, 2u into the matmul.
        tok_part = model.dec_embed.weight @ w_emb.T + gru.bias_ih_l0 - w_unit  # (V+1, 3h)
        pos_part = (
            model.pos_embed.weight @ w_pos.T
            if model.pos_embed is not None
            else torch.zeros(n_pos, 3 * h, device=dev)
        )  # (n_pos, 3h)
        self.table = (pos_part[:, None, :] + tok_part[None, :, :]).contiguous()  # (n_pos, V+1, 3h)
        self.z_part = z @ w_z.T  # (B, 3h)
        self.slots = model._slots(z) if s else torch.zeros(b, n_pos, 0, device=dev)  # (B, n_pos, s)
        self.w_su = torch.cat([w_slot.T, 2.0 * w_unit[None, :]], 0)  # (s+1, 3h)
        self.su = torch.empty(b, s + 1, device=dev)  # slot t and the unit input of step t
        self.w_hh_t, self.b_hh = w_hh.T, gru.bias_hh_l0  # (h, 3h), (3h,)
        self.tok_w_t, self.tok_b = model.token_head.weight.T, model.token_head.bias  # (h, V)
        lin1, lin2 = model.param_head[0], model.param_head[2]
        self.p1_w_t = lin1.weight[:, :h].T  # (h, h)
        self.p1_tok = model.out_embed.weight @ lin1.weight[:, h:].T + lin1.bias  # (V, h)
        self.p2_w_t, self.p2_b = lin2.weight.T, lin2.bias  # (h, V), (V,)
        self.h = h

    def keep(self, rows: torch.Tensor) -> None:
        """Keeps only these rows of the batch (bool mask)."""
        self.z_part, self.slots, self.su = self.z_part[rows], self.slots[rows], self.su[rows]

    def gru(
        self, h: torch.Tensor, prev: torch.Tensor, prev_unit: torch.Tensor, t: int
    ) -> torch.Tensor:
        k = self.h
        self.su[:, :-1] = self.slots[:, t]
        self.su[:, -1] = prev_unit
        gi = self.table[t][prev]  # (B, 3h), a new tensor
        gi.add_(self.z_part).addmm_(self.su, self.w_su)
        gh = torch.addmm(self.b_hh, h, self.w_hh_t)  # (B, 3h)
        rz = gi[:, : 2 * k].add_(gh[:, : 2 * k]).sigmoid_()  # (B, 2h): reset r, update u
        n = torch.addcmul(gi[:, 2 * k :], rz[:, :k], gh[:, 2 * k :]).tanh_()  # (B, h)
        return torch.lerp(n, h, rz[:, k:])  # (B, h) = (1 - u) n + u h

    def token_logits(self, h: torch.Tensor) -> torch.Tensor:
        return torch.addmm(self.tok_b, h, self.tok_w_t)  # (B, V)

    def param_raw(self, h: torch.Tensor, tok: torch.Tensor) -> torch.Tensor:
        hid = torch.addmm(self.p1_tok[tok], h, self.p1_w_t).tanh_()  # (B, h)
        return torch.addmm(self.p2_b, hid, self.p2_w_t).gather(1, tok[:, None])[:, 0]  # (B,)


def kl_divergence(post: Posterior) -> torch.Tensor:
    """KL(q(z|x) || N(0, I)) per example, summed over latent dims: (B,)."""
    return 0.5 * (post.mu.pow(2) + post.logvar.exp() - 1.0 - post.logvar).sum(-1)


class LossParts(NamedTuple):
    total: torch.Tensor
    token: torch.Tensor  # mean cross-entropy per target token (EOS included)
    param: torch.Tensor  # mean squared error per parameter, in units of the token's range
    kl: torch.Tensor  # mean over examples of the KL summed over latent dims
    token_correct: torch.Tensor  # teacher-forced correct tokens (count)
    token_count: torch.Tensor
    param_count: torch.Tensor


def vae_loss(
    out: VAEOutput, batch: TokenBatch, beta: float, param_weight: float = 1.0
) -> LossParts:
    """Token cross-entropy + param_weight x parameter MSE + beta x KL (see LossParts)."""
    ids = batch.ids.to(out.logits.device)  # (B, T)
    t = ids.shape[1]
    valid = torch.arange(t, device=ids.device)[None, :] < batch.lengths.to(ids.device)[:, None]
    ce = F.cross_entropy(out.logits.transpose(1, 2), ids, reduction="none")  # (B, T)
    n_tok = valid.sum()
    token = (ce * valid).sum() / n_tok
    has = valid & T_HAS_PARAM.to(ids.device)[ids]
    target_unit = value_to_unit(ids, batch.params.to(ids.device))  # (B, T)
    raw = out.param_raw.gather(2, ids.unsqueeze(-1)).squeeze(-1)  # (B, T)
    pred_unit = raw_to_unit(ids, raw)
    n_par = has.sum()
    param = ((pred_unit - target_unit).pow(2) * has).sum() / n_par.clamp(min=1)
    kl = kl_divergence(out.posterior).mean()
    total = token + param_weight * param + beta * kl
    correct = ((out.logits.argmax(-1) == ids) & valid).sum()
    return LossParts(total, token, param, kl, correct, n_tok, n_par)
