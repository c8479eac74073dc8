"""The lower-layer networks: a stateless MLP (the proposed one) and an LSTM (the baseline).

Both map ``x = [z(f_k), z(f_upper)]`` (d_in = 18 + n_upper) to ``[z(f̂_{k+1}), z(l̂_{k+1})]``
(d_out = 36) and share one call form ``y, state = model(x, state)``; the MLP's state is
always ``None``.
"""

from __future__ import annotations

import torch
from torch import nn

from ..errors import InvalidInput, check_choice

__all__ = ["MODEL_KINDS", "LSTMLowerLayer", "MLPLowerLayer", "make_model", "parameter_count"]

MODEL_KINDS = ("mlp", "lstm")

LSTMState = tuple[torch.Tensor, torch.Tensor]


def _check_dims(d_in: int, d_out: int, hidden: int) -> None:
    for name, v in (("d_in", d_in), ("d_out", d_out), ("hidden", hidden)):
        if not isinstance(v, int) or isinstance(v, bool) or v < 1:
            raise InvalidInput(f"{name}={v!r} must be an int >= 1")


class MLPLowerLayer(nn.Module):
    """Four fully connected layers, tanh after all but the last::

        Linear(d_in, 200) tanh Linear(200, 200) tanh Linear(200, 200) tanh Linear(200, d_out)

    Stateless: applied independently to every step of ``x`` (..., d_in), e.g. (B, L, d_in)
    or (d_in,). ``forward(x, state=None)`` returns ``(y (..., d_out), None)``.
    """

    kind = "mlp"

    def __init__(self, d_in: int, d_out: int = 36, hidden: int = 200):
        super().__init__()
        _check_dims(d_in, d_out, hidden)
        self.d_in, self.d_out, self.hidden = d_in, d_out, hidden
        self.net = nn.Sequential(
            nn.Linear(d_in, hidden),
            nn.Tanh(),
            nn.Linear(hidden, hidden),
            nn.Tanh(),
            nn.Linear(hidden, hidden),
            nn.Tanh(),
            nn.Linear(hidden, d_out),
        )

    def forward(self, x: torch.Tensor, state: None = None) -> tuple[torch.Tensor, None]:
        if x.shape[-1] != self.d_in:
            raise InvalidInput(
                f"MLPLowerLayer expects x of shape (..., {self.d_in}), got {tuple(x.shape)}"
            )
        return self.net(x), None


class LSTMLowerLayer(nn.Module):
    """Three stacked LSTM layers of 200 units and a Linear(200, d_out) read-out.

    ``forward(x, state=None) -> (y, state)`` with ``x`` (B, L, d_in) batch-first,
    (L, d_in) one unbatched sequence or (d_in,) one step; ``y`` has the same leading
    shape with d_out last. ``state = (h, c)``, each (3, B, 200) (or (3, 200) unbatched),
    carries across calls; ``None`` starts from zeros.
    """

    kind = "lstm"

    def __init__(self, d_in: int, d_out: int = 36, hidden: int = 200, layers: int = 3):
        super().__init__()
        _check_dims(d_in, d_out, hidden)
        if not isinstance(layers, int) or layers < 1:
            raise InvalidInput(f"layers={layers!r} must be an int >= 1")
        self.d_in, self.d_out, self.hidden, self.layers = d_in, d_out, hidden, layers
        self.lstm = nn.LSTM(d_in, hidden, num_layers=layers, batch_first=True)
        self.head = nn.Linear(hidden, d_out)

    def forward(
        self, x: torch.Tensor, state: LSTMState | None = None
    ) -> tuple[torch.Tensor, LSTMState]:
        if x.shape[-1] != self.d_in or x.dim() not in (1, 2, 3):
            raise InvalidInput(
                f"LSTMLowerLayer expects x of shape (B, L, {self.d_in}), (L, {self.d_in}) or "
                f"({self.d_in},), got {tuple(x.shape)}"
            )
        single = x.dim() == 1
        if single:
            x = x.unsqueeze(0)  # one unbatched step: (1, d_in)
        h, state = self.lstm(x, state)
        y = self.head(h)
        return (y.squeeze(0) if single else y), state


def make_model(kind: str, d_in: int, d_out: int = 36, hidden: int = 200) -> nn.Module:
    """A fresh lower layer: ``kind`` is ``"mlp"`` or ``"lstm"``."""
    check_choice("model", kind, MODEL_KINDS)
    if kind == "mlp":
        return MLPLowerLayer(d_in, d_out, hidden)
    return LSTMLowerLayer(d_in, d_out, hidden)


def parameter_count(model: nn.Module) -> int:
    """Number of trainable scalar parameters."""
    return sum(p.numel() for p in model.parameters() if p.requires_grad)
