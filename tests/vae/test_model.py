"""Encode/decode shapes, masked validity, the fast decode step against the teacher-forced pass."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from leaps_mj.dsl.ast import Program
from leaps_mj.dsl.grammar import BatchGrammar, GrammarConfig
from leaps_mj.dsl.tokens import VOCAB_SIZE, Tok
from leaps_mj.vae.data import encode_programs, strictly_valid, to_bounded, value_to_unit
from leaps_mj.vae.model import ProgramVAE, kl_divergence, vae_loss

from .tiny import TINY, sample_programs


def test_token_batch_layout(programs) -> None:
    batch = encode_programs(programs, TINY.max_tokens)
    lengths = [len(p) + 1 for p in programs]
    assert batch.ids.shape == (32, max(lengths)) and batch.ids.dtype == torch.int64
    assert batch.lengths.tolist() == lengths
    for b, n in enumerate(lengths):
        assert batch.ids[b, n - 1] == Tok.EOS and (batch.ids[b, n:] == Tok.PAD).all()
    with pytest.raises(ValueError, match="max_tokens=5"):
        encode_programs(programs, 5)


def test_shapes(tiny_model: ProgramVAE, programs) -> None:
    batch = encode_programs(programs, TINY.max_tokens)
    out = tiny_model(batch, sample=False)
    b, t = batch.ids.shape
    assert out.logits.shape == (b, t, VOCAB_SIZE) and out.param_raw.shape == (b, t, VOCAB_SIZE)
    assert out.posterior.mu.shape == (b, TINY.latent_dim) and out.z.shape == (b, TINY.latent_dim)
    z = tiny_model.encode(programs)
    assert z.shape == (32, TINY.latent_dim)
    torch.testing.assert_close(z, out.posterior.mu)
    decoded = tiny_model.decode(z)
    assert len(decoded) == 32 and all(isinstance(p, Program) for p in decoded)
    assert kl_divergence(out.posterior).shape == (b,)
    parts = vae_loss(out, batch, beta=0.1)
    assert parts.total.ndim == 0 and parts.token > 0 and parts.param >= 0 and parts.kl >= 0


def test_encoder_ignores_padding(tiny_model: ProgramVAE, programs) -> None:
    """A program's latent does not depend on what else is in its batch (padding)."""
    alone = torch.cat([tiny_model.encode([p]) for p in programs[:6]])
    together = tiny_model.encode(programs[:6])
    torch.testing.assert_close(alone, together, atol=1e-5, rtol=0)


def test_masked_decodes_of_an_untrained_model_are_valid(tiny_model: ProgramVAE) -> None:
    rng = np.random.default_rng(0)
    z = rng.standard_normal((200, TINY.latent_dim)).astype(np.float32) * 3
    for greedy in (True, False):
        dec = tiny_model.decode_tokens(z, greedy=greedy, rng=rng)
        assert strictly_valid(dec).all()
        assert dec.ids.shape[1] <= TINY.max_tokens + 1
    programs = tiny_model.decode(z)  # strict parse inside
    assert all(len(p) <= TINY.max_tokens for p in programs)
    # Without the mask the lenient parser still reads every decode.
    assert len(tiny_model.decode(z, mask=False)) == 200


def test_sampled_decoding_is_seeded(tiny_model: ProgramVAE) -> None:
    z = torch.randn(16, TINY.latent_dim)
    a = tiny_model.decode(z, greedy=False, rng=np.random.default_rng(5), temperature=2.0)
    b = tiny_model.decode(z, greedy=False, rng=np.random.default_rng(5), temperature=2.0)
    assert a == b
    with pytest.raises(ValueError, match="rng"):
        tiny_model.decode(z, greedy=False)


def test_fast_decode_step_equals_the_teacher_forced_pass(tiny_model: ProgramVAE) -> None:
    """Greedy masked decode == argmax of the teacher-forced nn.GRU pass fed that decode."""
    torch.manual_seed(1)
    z = torch.randn(48, TINY.latent_dim) * 2
    dec = tiny_model.decode_tokens(z)
    ids, params = torch.from_numpy(dec.ids), torch.from_numpy(dec.params)
    with torch.no_grad():
        unit = value_to_unit(ids, params)
        prev_ids = torch.cat([torch.full_like(ids[:, :1], tiny_model.bos), ids[:, :-1]], 1)
        prev_unit = torch.cat([torch.zeros_like(unit[:, :1]), unit[:, :-1]], 1)
        h0 = torch.tanh(tiny_model.z_to_h(z)).unsqueeze(0)
        out, _ = tiny_model.decoder(tiny_model._decoder_inputs(prev_ids, prev_unit, z), h0)
        logits = tiny_model.token_head(out).numpy()
        raw = tiny_model._param_raw(out, ids).gather(2, ids.unsqueeze(-1)).squeeze(-1)
    torch.testing.assert_close(to_bounded(ids, raw), params, atol=1e-5, rtol=0)
    g = BatchGrammar(GrammarConfig(max_tokens=TINY.max_tokens, vocab_size=VOCAB_SIZE))
    state = g.initial(len(z))
    for t in range(ids.shape[1]):
        best = np.where(g.mask(state), logits[:, t], -np.inf).argmax(1)
        best = np.where(state.phase == 4, Tok.PAD, best)
        assert (best == dec.ids[:, t]).all(), t
        state = g.step(state, dec.ids[:, t])


def test_overfits_32_programs_to_exact_reconstruction() -> None:
    """A tiny model memorises 32 programs: every token sequence comes back exactly."""
    torch.manual_seed(0)
    programs = sample_programs(32, seed=1)
    model = ProgramVAE(TINY)
    batch = encode_programs(programs, TINY.max_tokens)
    opt = torch.optim.Adam(model.parameters(), lr=5e-3)
    width = batch.ids.shape[1]
    exact, param_err = 0, np.inf
    for step in range(1, 601):
        parts = vae_loss(model(batch, sample=False), batch, beta=0.0, param_weight=10.0)
        opt.zero_grad()
        parts.total.backward()
        opt.step()
        if step % 50 == 0:
            model.eval()
            dec = model.decode_tokens(model.encode(programs))
            model.train()
            exact = sum(
                (dec.ids[b, : len(p) + 1] == batch.ids[b, : len(p) + 1].numpy()).all()
                for b, p in enumerate(programs)
            )
            if exact == 32:  # then the widths agree
                param_err = np.abs(dec.params[:, :width] - batch.params.numpy()).mean()
                if param_err < 0.01:
                    break
    assert exact == 32
    assert param_err < 0.01  # mean absolute error, physical units (0 where no parameter)
