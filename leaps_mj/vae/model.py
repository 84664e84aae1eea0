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
from leaps_mj.dsl.grammar import DONE, BatchGrammar, GrammarConfig
from leaps_mj.dsl.tokens import VOCAB_SIZE, Tok
from leaps_mj.vae.data import (
    T_HAS_PARAM,
    Decoded,
    TokenBatch,
    encode_programs,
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
    hidden_dim: int = 256
    """GRU hidden size of the encoder (per direction) and of the decoder."""
    max_tokens: int = 64
    """Longest program (without EOS) it reads and writes; a decode has max_tokens + 1 steps."""
    position_dim: int = 16
    """Size of the decoder's position embedding (0: none); it spares the GRU from counting."""
    vocab_size: int = VOCAB_SIZE
    """Number of token ids (leaps_mj.dsl.tokens.VOCAB_SIZE when the model was made)."""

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
    """Encoder: bidirectional GRU over (token, parameter) pairs -> mu, logvar. Decoder: GRU fed
    the previous token, its parameter and z; emits token logits and a raw parameter per token,
    mapped into the token's range by the DSL's sigmoid/tanh maps.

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
        self.enc_fwd = nn.GRU(e + 1, h, batch_first=True)
        self.enc_bwd = nn.GRU(e + 1, h, batch_first=True)
        self.to_posterior = nn.Linear(2 * h, 2 * d)
        self.dec_embed = nn.Embedding(v + 1, e)  # index v = start of sequence
        self.z_to_h = nn.Linear(d, h)
        p = c.position_dim
        self.pos_embed = nn.Embedding(c.max_tokens + 1, p) if p else None
        self.decoder = nn.GRU(e + 1 + d + p, h, batch_first=True)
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
        x = torch.cat([self.enc_embed(ids), 2.0 * unit.unsqueeze(-1) - 1.0], -1)  # (B, T, e+1)
        lengths = batch.lengths.to(dev)  # (B,)
        t = torch.arange(ids.shape[1], device=dev)[None, :]  # (1, T)
        # Each sequence reversed within its own length (padding stays at the end), so a plain
        # forward GRU over it is the backward direction; both read their state at length - 1.
        rev = torch.where(t < lengths[:, None], lengths[:, None] - 1 - t, t)  # (B, T)
        x_rev = x.gather(1, rev.unsqueeze(-1).expand_as(x))  # (B, T, e+1)
        rows, last = torch.arange(len(ids), device=dev), lengths - 1
        h_fwd = self.enc_fwd(x)[0][rows, last]  # (B, h)
        h_bwd = self.enc_bwd(x_rev)[0][rows, last]  # (B, h)
        stats = self.to_posterior(torch.cat([h_fwd, h_bwd], -1))  # (B, 2d)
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
        return torch.cat(parts, -1)  # (B, T, e+1+d+p)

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
        """
        if not greedy and rng is None:
            raise ValueError("sampling needs an rng (np.random.Generator)")
        dev = self.to_posterior.weight.device
        z = torch.as_tensor(np.asarray(z, np.float32) if isinstance(z, np.ndarray) else z)
        z = z.to(device=dev, dtype=torch.float32)
        b = z.shape[0]
        budget = (
            self.config.max_tokens
            if max_tokens is None
            else min(max_tokens, self.config.max_tokens)
        )
        grammar = BatchGrammar(GrammarConfig(max_tokens=budget))
        state = grammar.initial(b)
        ids_out = np.zeros((b, grammar.steps), np.int64)
        params_out = np.zeros((b, grammar.steps), np.float32)
        done = np.zeros(b, bool)
        step = _DecoderStep(self, z)
        h = torch.tanh(self.z_to_h(z))  # (B, h)
        prev = torch.full((b,), self.bos, dtype=torch.long, device=dev)
        prev_unit = torch.zeros(b, device=dev)
        for t in range(grammar.steps):
            h = step.gru(h, prev, prev_unit, t)  # (B, h)
            logits = step.token_logits(h).cpu().numpy()  # (B, V)
            if mask:
                logits = np.where(grammar.mask(state), logits, -np.inf)
            if greedy:
                tok = logits.argmax(1)
            else:
                gumbel = rng.gumbel(size=logits.shape)
                tok = (logits / max(temperature, 1e-6) + gumbel).argmax(1)
            tok = np.where(done, Tok.PAD, tok)  # (B,)
            prev = torch.from_numpy(tok).to(dev)
            prev_unit = raw_to_unit(prev, step.param_raw(h, prev))  # (B,)
            ids_out[:, t] = tok
            params_out[:, t] = unit_to_value(prev, prev_unit).cpu().numpy()
            if mask:
                state = grammar.step(state, tok, check=False)
                done = state.phase == DONE
            else:
                done = done | (tok == Tok.EOS)
            if done.all():
                break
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
        parts = []
        for i in range(0, len(programs), batch_size):
            post = self.posterior(
                encode_programs(programs[i : i + batch_size], self.config.max_tokens)
            )
            z = post.mu
            if sample:
                eps = torch.from_numpy(rng.standard_normal(z.shape).astype(np.float32))
                z = z + torch.exp(0.5 * post.logvar) * eps.to(z.device)
            parts.append(z)
        if not parts:
            return torch.zeros((0, self.config.latent_dim))
        return torch.cat(parts, 0)

    def decode(
        self,
        z: torch.Tensor | np.ndarray,
        *,
        mask: bool = True,
        greedy: bool = True,
        temperature: float = 1.0,
        rng: np.random.Generator | None = None,
        batch_size: int = 4096,
    ) -> list[Program]:
        """Programs from latents (B, D). With the mask (default) every decode is valid and is read
        by the strict parser; without it the lenient parser reads it (never fails)."""
        out: list[Program] = []
        for i in range(0, len(z), batch_size):
            dec = self.decode_tokens(
                z[i : i + batch_size], mask=mask, greedy=greedy, temperature=temperature, rng=rng
            )
            out.extend(to_programs(dec, strict=mask))
        return out


class _DecoderStep:
    """One decoder step for a whole batch, with the weights of ``ProgramVAE.decoder`` refolded
    for speed: the embedding and z parts of the GRU input projection become a table lookup and a
    constant, and the parameter head reads only the chosen token's output. It computes the same
    function as the teacher-forced ``nn.GRU`` pass (a test checks it)."""

    def __init__(self, model: ProgramVAE, z: torch.Tensor) -> None:
        e = model.config.embed_dim
        gru = model.decoder
        w_ih, w_hh = gru.weight_ih_l0, gru.weight_hh_l0  # (3h, e+1+d), (3h, h)
        # The unit input enters as 2u - 1: fold the -1 into the table.
        emb = model.dec_embed.weight @ w_ih[:, :e].T + gru.bias_ih_l0 - w_ih[:, e]  # (V+1, 3h)
        self.emb_table = emb
        self.w_unit = 2.0 * w_ih[:, e]  # (3h,)
        d = model.config.latent_dim
        self.z_part = z @ w_ih[:, e + 1 : e + 1 + d].T  # (B, 3h)
        if model.pos_embed is not None:
            self.pos_table = model.pos_embed.weight @ w_ih[:, e + 1 + d :].T  # (T, 3h)
        else:
            self.pos_table = torch.zeros(model.config.max_tokens + 1, w_ih.shape[0])
        self.w_hh_t, self.b_hh = w_hh.T, gru.bias_hh_l0  # (h, 3h), (3h,)
        self.tok_w_t, self.tok_b = model.token_head.weight.T, model.token_head.bias  # (h, V)
        lin1, lin2 = model.param_head[0], model.param_head[2]
        h = model.config.hidden_dim
        self.p1_w_t = lin1.weight[:, :h].T  # (h, h)
        self.p1_tok = model.out_embed.weight @ lin1.weight[:, h:].T + lin1.bias  # (V, h)
        self.p2_w, self.p2_b = lin2.weight, lin2.bias  # (V, h), (V,)

    def gru(
        self, h: torch.Tensor, prev: torch.Tensor, prev_unit: torch.Tensor, t: int
    ) -> torch.Tensor:
        gi = self.emb_table[prev] + prev_unit[:, None] * self.w_unit + self.z_part  # (B, 3h)
        gi = gi + self.pos_table[t]
        gh = torch.addmm(self.b_hh, h, self.w_hh_t)  # (B, 3h)
        i_r, i_z, i_n = gi.chunk(3, 1)
        h_r, h_z, h_n = gh.chunk(3, 1)
        r = torch.sigmoid(i_r + h_r)
        u = torch.sigmoid(i_z + h_z)
        n = torch.tanh(i_n + r * h_n)
        return n + u * (h - n)  # (B, h) = (1 - u) n + u h

    def token_logits(self, h: torch.Tensor) -> torch.Tensor:
        return torch.addmm(self.tok_b, h, self.tok_w_t)  # (B, V)

    def param_raw(self, h: torch.Tensor, tok: torch.Tensor) -> torch.Tensor:
        hid = torch.tanh(h @ self.p1_w_t + self.p1_tok[tok])  # (B, h)
        return (hid * self.p2_w[tok]).sum(1) + self.p2_b[tok]  # (B,)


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
