"""Cross-modal transformer: encoder self-attention over BEV tokens, decoder over map queries.

Attention is written with explicit MatMul and Softmax (no fused SDPA, no nn.MultiheadAttention)
so that the opset-17 export is a plain, tract-friendly graph. Post-norm as in the paper and
DETR (``norm_first = false``): each sub-layer is followed by the residual add and LayerNorm.

The paper's modification: in the decoder's cross-attention the VALUE also carries the BEV
positional embedding (``pe_in_value``), so a query's output says *where* its evidence is,
which is what a pose needs. The keys always carry it (DETR).

Key padding (the decoder's self-attention over map queries) adds ``(mask - 1) * 1e4`` to the
scores. That additive term sits between a MatMul and the Softmax, both of which stay float in
our int8 export (only Conv/MatMul/Gemm are quantized), so it never reaches a quantized op.
"""

from __future__ import annotations

import math

import torch
from torch import nn

from ..config import TransformerConfig

MASK_BIAS = 1e4


class Attention(nn.Module):
    """Multi-head attention: softmax(Q K^T / sqrt(dh) + bias) V with separate projections."""

    def __init__(self, d: int, heads: int, dropout: float) -> None:
        super().__init__()
        self.h, self.dh = heads, d // heads
        self.q = nn.Linear(d, d)
        self.k = nn.Linear(d, d)
        self.v = nn.Linear(d, d)
        self.o = nn.Linear(d, d)
        self.drop = nn.Dropout(dropout)
        self.scale = 1.0 / math.sqrt(self.dh)
        # Training only: keep the attention probabilities of the last call for the auxiliary
        # attention loss (network/attn_target.py). Off in export, so the graph is unchanged.
        self.keep_probs = False
        self.probs: torch.Tensor | None = None

    def _split(self, x: torch.Tensor) -> torch.Tensor:
        b, n, _ = x.shape
        return x.reshape(b, n, self.h, self.dh).transpose(1, 2)  # [B, h, N, dh]

    def forward(self, q: torch.Tensor, k: torch.Tensor, v: torch.Tensor,
                key_bias: torch.Tensor | None = None) -> torch.Tensor:
        """q [B, Nq, d], k and v [B, Nk, d], key_bias [B, 1, 1, Nk] or None."""
        b, nq, d = q.shape
        qh = self._split(self.q(q) * self.scale)
        kh = self._split(self.k(k))
        vh = self._split(self.v(v))
        s = torch.matmul(qh, kh.transpose(2, 3))  # [B, h, Nq, Nk]
        if key_bias is not None:
            s = s + key_bias
        p = torch.softmax(s, dim=-1)
        self.probs = p if self.keep_probs else None
        p = self.drop(p)
        o = torch.matmul(p, vh).transpose(1, 2).reshape(b, nq, d)
        return self.o(o)


class FFN(nn.Module):
    def __init__(self, d: int, hidden: int, dropout: float) -> None:
        super().__init__()
        self.l1 = nn.Linear(d, hidden)
        self.l2 = nn.Linear(hidden, d)
        self.act = nn.ReLU()
        self.drop = nn.Dropout(dropout)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.l2(self.drop(self.act(self.l1(x))))


class _Sub(nn.Module):
    """Residual + LayerNorm around one sub-layer, post-norm or pre-norm."""

    def __init__(self, d: int, norm_first: bool, dropout: float) -> None:
        super().__init__()
        self.norm = nn.LayerNorm(d)
        self.norm_first = norm_first
        self.drop = nn.Dropout(dropout)

    def pre(self, x: torch.Tensor) -> torch.Tensor:
        return self.norm(x) if self.norm_first else x

    def post(self, x: torch.Tensor, y: torch.Tensor) -> torch.Tensor:
        x = x + self.drop(y)
        return x if self.norm_first else self.norm(x)


class EncoderLayer(nn.Module):
    """Self-attention over BEV tokens (positions added to Q and K), then FFN."""

    def __init__(self, cfg: TransformerConfig) -> None:
        super().__init__()
        d = cfg.d_model
        self.attn = Attention(d, cfg.heads, cfg.dropout)
        self.ffn = FFN(d, cfg.ffn, cfg.dropout)
        self.s1 = _Sub(d, cfg.norm_first, cfg.dropout)
        self.s2 = _Sub(d, cfg.norm_first, cfg.dropout)

    def forward(self, x: torch.Tensor, pos: torch.Tensor) -> torch.Tensor:
        h = self.s1.pre(x)
        qk = h + pos
        x = self.s1.post(x, self.attn(qk, qk, h))
        return self.s2.post(x, self.ffn(self.s2.pre(x)))


class DecoderLayer(nn.Module):
    """Map-query self-attention (key padding by element mask), cross-attention to the BEV
    memory (key = memory + pos; value = memory + pos when ``pe_in_value``), FFN."""

    def __init__(self, cfg: TransformerConfig) -> None:
        super().__init__()
        d = cfg.d_model
        self.pe_in_value = cfg.pe_in_value
        self.self_attn = Attention(d, cfg.heads, cfg.dropout)
        self.cross_attn = Attention(d, cfg.heads, cfg.dropout)
        self.ffn = FFN(d, cfg.ffn, cfg.dropout)
        self.s1 = _Sub(d, cfg.norm_first, cfg.dropout)
        self.s2 = _Sub(d, cfg.norm_first, cfg.dropout)
        self.s3 = _Sub(d, cfg.norm_first, cfg.dropout)

    def forward(self, q: torch.Tensor, mem: torch.Tensor, pos: torch.Tensor, key_bias: torch.Tensor,
                qpos: torch.Tensor | None = None) -> torch.Tensor:
        """``qpos`` [B, E, d]: the queries' own positions (DETR's query_pos), added to the
        query and key of the self-attention and to the query of the cross-attention."""
        h = self.s1.pre(q)
        hp = h if qpos is None else h + qpos
        q = self.s1.post(q, self.self_attn(hp, hp, h, key_bias))
        h = self.s2.pre(q)
        hp = h if qpos is None else h + qpos
        key = mem + pos
        value = key if self.pe_in_value else mem
        q = self.s2.post(q, self.cross_attn(hp, key, value))
        return self.s3.post(q, self.ffn(self.s3.pre(q)))


def _cross_attentions(t: "CrossModalTransformer") -> list[Attention]:
    out = []
    for layer in t.decoder:
        assert isinstance(layer, DecoderLayer)
        out.append(layer.cross_attn)
    return out


def keep_cross_attention(t: "CrossModalTransformer", on: bool) -> None:
    """Switch the decoder's cross-attention modules to keep (or drop) their probabilities."""
    for a in _cross_attentions(t):
        a.keep_probs = on
        a.probs = None


def cross_attention(t: "CrossModalTransformer") -> list[torch.Tensor]:
    """The probabilities [B, h, E, N] each decoder layer kept on the last forward."""
    return [a.probs for a in _cross_attentions(t) if a.probs is not None]


class CrossModalTransformer(nn.Module):
    """BEV tokens [B, N, d] + pos [1, N, d] + map queries [B, E, d] + element mask [B, E]
    -> transformed queries [B, E, d]. ``encoder = false`` skips the encoder (ablation)."""

    def __init__(self, cfg: TransformerConfig) -> None:
        super().__init__()
        n_enc = cfg.encoder_layers if cfg.encoder else 0
        self.encoder = nn.ModuleList(EncoderLayer(cfg) for _ in range(n_enc))
        self.decoder = nn.ModuleList(DecoderLayer(cfg) for _ in range(cfg.decoder_layers))
        self.enc_norm = nn.LayerNorm(cfg.d_model) if cfg.norm_first and n_enc else None
        self.dec_norm = nn.LayerNorm(cfg.d_model) if cfg.norm_first else None

    def forward(self, tokens: torch.Tensor, pos: torch.Tensor, queries: torch.Tensor,
                element_mask: torch.Tensor, qpos: torch.Tensor | None = None) -> torch.Tensor:
        mem = tokens
        for layer in self.encoder:
            mem = layer(mem, pos)
        if self.enc_norm is not None:
            mem = self.enc_norm(mem)
        key_bias = ((element_mask - 1.0) * MASK_BIAS)[:, None, None, :]
        q = queries
        for layer in self.decoder:
            q = layer(q, mem, pos, key_bias, qpos)
        if self.dec_norm is not None:
            q = self.dec_norm(q)
        return q
