"""The run-time lower layer: a trained network plus its normalizer, in physical units.

Error feedback and units. The run time feeds the network

    f_upper = f_upper(k+10) + (f_upper(k+1) − f̂(k+1))

With the per-channel z-score ``z(x) = (x − μ)/σ`` this sum is an affine combination
(weights 1, 1, −1, summing to 1), so it commutes with ``z`` exactly::

    z(a + b − c) = (a + b − c − μ)/σ = z(a) + z(b) − z(c)

(equal up to float rounding). What does NOT commute is treating the error alone as a
state: ``z(b − c) = (b − c − μ)/σ = z(b) − z(c) − μ/σ``, off by the mean term ``μ/σ``;
an error (a difference) must be scaled by ``1/σ`` only. To keep this out of the way,
efb_pin forms the sum in PHYSICAL units and passes it to :meth:`LowerLayer.step`, which
normalises it like any upper-layer state.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np
import torch
from torch import nn

from .._checks import check_array
from ..errors import InvalidInput, check_choice
from ..presets import Recipe
from ..state import STATE_DIM
from .dataset import UPPER_CONTENTS, Normalizer

__all__ = ["LowerLayer", "LowerLayerBase"]


class LowerLayerBase:
    """What every run-time lower layer shares, whatever runs its network (torch here,
    onnxruntime in :class:`~efb_pin.learning.onnx.OnnxLowerLayer`): the upper-layer
    content, the normaliser, the config and the recurrent state carried between calls.

    A subclass sets ``upper``, ``upper_channels``, ``n_upper``, ``normalizer``, ``config``
    and ``_state`` and gives ``kind``, ``step``, ``step_batch`` and ``predict``.
    """

    normalizer: Normalizer
    config: dict
    _state: Any = None

    @property
    def recipe(self) -> Recipe | None:
        """The training :class:`~efb_pin.presets.Recipe` (its ``stride`` is the number
        of 2 ms steps between network calls), or None if the config does not record it."""
        r = self.config.get("recipe")
        return Recipe.from_dict(r) if isinstance(r, dict) else None

    def reset(self) -> None:
        """Forget the recurrent state (start of a new run); a no-op for the MLP."""
        self._state = None

    def get_state(self) -> Any:
        """The recurrent state carried between calls (None for the MLP or after reset)."""
        return self._state

    def set_state(self, state: Any) -> None:
        """Restore a state from :meth:`get_state` (e.g. to undo a trial pass)."""
        self._state = state

    def normalize_f(self, f: np.ndarray, channels: Sequence[int] | None = None) -> np.ndarray:
        """Follower values (..., 18) (or (..., len(channels))) [physical] to z-scores."""
        return self.normalizer.normalize_f(f, channels)

    def denormalize_f(self, z: np.ndarray, channels: Sequence[int] | None = None) -> np.ndarray:
        """Inverse of :meth:`normalize_f`."""
        return self.normalizer.denormalize_f(z, channels)


class LowerLayer(LowerLayerBase):
    """A lower-layer network with its normalizer, stepped in physical units.

    Args:
        model: an :class:`~efb_pin.learning.models.MLPLowerLayer` or ``LSTMLowerLayer``
            with ``d_in = 18 + n_upper`` and ``d_out = 36``.
        normalizer: the training set's :class:`~efb_pin.learning.dataset.Normalizer`.
        upper: upper-layer content name, a key of ``UPPER_CONTENTS``.
        config: the checkpoint sidecar / training config (kept for reference).

    States are ordered ``[θ (6), θ̇ (6), τ (6)]`` for the used joints J1 J2 J4 J5 J6 J7,
    in [rad, rad/s, N·m]. ``f_upper`` carries the first ``n_upper`` of these channels.
    """

    def __init__(
        self, model: nn.Module, normalizer: Normalizer, upper: str, config: dict | None = None
    ):
        check_choice("upper", upper, UPPER_CONTENTS)
        self.upper = upper
        self.upper_channels: tuple[int, ...] = UPPER_CONTENTS[upper]
        self.n_upper = len(self.upper_channels)
        d_in = getattr(model, "d_in", None)
        if d_in != STATE_DIM + self.n_upper or getattr(model, "d_out", None) != 2 * STATE_DIM:
            raise InvalidInput(
                f"model has d_in={d_in}, d_out={getattr(model, 'd_out', None)}; upper={upper!r} needs "
                f"d_in={STATE_DIM + self.n_upper}, d_out={2 * STATE_DIM}"
            )
        self.model = model.eval()
        self.normalizer = normalizer
        self.config = dict(config or {})
        self._state: Any = None

    @property
    def kind(self) -> str:
        """``"mlp"`` or ``"lstm"``."""
        return self.model.kind

    def _inputs(self, f: np.ndarray, f_upper: np.ndarray) -> torch.Tensor:
        z = np.concatenate(
            [
                self.normalizer.normalize_f(f),
                self.normalizer.normalize_f(f_upper, self.upper_channels),
            ],
            axis=-1,
        )
        return torch.from_numpy(z.astype(np.float32))

    def _outputs(self, y: torch.Tensor) -> tuple[np.ndarray, np.ndarray]:
        y64 = y.detach().numpy().astype(np.float64)
        return (
            self.normalizer.denormalize_f(y64[..., :STATE_DIM]),
            self.normalizer.denormalize_l(y64[..., STATE_DIM:]),
        )

    def step(self, f_k: np.ndarray, f_upper: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """One network call (one 20 ms coarse step).

        Args:
            f_k: current follower state (18,) [rad, rad/s, N·m].
            f_upper: upper-layer input (n_upper,), physical units; with error feedback
                the caller passes ``f_upper(k+10) + (f_upper(k+1) − f̂(k+1))``.

        Returns:
            ``(f_hat (18,), l_hat (18,))``: the predicted next follower state and the
            leader state (the follower's command), physical units, float64. The LSTM
            state is carried to the next call; :meth:`reset` clears it.
        """
        f = check_array(f_k, "f_k", (STATE_DIM,))
        u = check_array(f_upper, "f_upper", (self.n_upper,))
        x = self._inputs(f, u).reshape(1, 1, -1)
        with torch.no_grad():
            y, self._state = self.model(x, self._state)
        return self._outputs(y.reshape(-1))

    def step_batch(
        self, f_k: np.ndarray, f_upper: np.ndarray, states: list | None = None,
        exact: bool = True,
    ) -> tuple[np.ndarray, np.ndarray, list | None]:
        """One network call for B trials at once: row b is what :meth:`step` would give for
        ``f_k[b]``, ``f_upper[b]`` and recurrent state ``states[b]``.

        Args:
            f_k: (B, 18) current follower states [rad, rad/s, N·m].
            f_upper: (B, n_upper) upper-layer inputs, physical units.
            states: the B rows' recurrent states, as :meth:`get_state` gives them (None:
                all fresh). Ignored by the MLP.
            exact: the MLP's rows with the bits of B one-sample calls (each layer a batched
                matrix-vector product, ``torch.bmm``, the path a one-sample ``Linear`` takes;
                about a fifth of the cost of B calls). The LSTM has no such batched path in
                torch's oneDNN kernel: ``exact=True`` calls it row by row, ``exact=False`` once
                for the batch, whose float32 rounding differs from the one-sample calls in
                the last bits (then a trial is a statistical, not a bitwise, twin of its
                sequential run). The MLP with ``exact=False`` is one plain batched call.
        Returns:
            ``(f_hat (B, 18), l_hat (B, 18), states)``, states the B rows' new recurrent
            states (None for the MLP). ``self``'s own state (:meth:`step`) is not touched.
        """
        f = check_array(f_k, "f_k", ("B", STATE_DIM))
        u = check_array(f_upper, "f_upper", (len(f), self.n_upper))
        x = self._inputs(f, u)
        n = len(x)
        with torch.no_grad():
            if self.kind == "mlp":
                if not exact:
                    return (*self._outputs(self.model(x)[0]), None)
                y = x
                for layer in self.model.net:
                    if isinstance(layer, nn.Linear):  # matrix-vector per row, as for one sample
                        w = layer.weight.t().expand(n, -1, -1)
                        y = torch.bmm(y.view(n, 1, -1), w).view(n, -1) + layer.bias
                    else:
                        y = layer(y)
                return (*self._outputs(y), None)
            states = [None] * n if states is None else list(states)
            if len(states) != n:
                raise InvalidInput(f"states has {len(states)} rows, f_k has {n}")
            if exact:
                ys = []
                for b in range(n):
                    y, states[b] = self.model(x[b].reshape(1, 1, -1), states[b])
                    ys.append(y.reshape(-1))
                return (*self._outputs(torch.stack(ys)), states)
            zero = torch.zeros(self.model.layers, 1, self.model.hidden)
            h = torch.cat([zero if s is None else s[0] for s in states], dim=1)
            c = torch.cat([zero if s is None else s[1] for s in states], dim=1)
            y, (h, c) = self.model(x.reshape(n, 1, -1), (h, c))
            states = [(h[:, b : b + 1], c[:, b : b + 1]) for b in range(n)]
            return (*self._outputs(y.reshape(n, -1)), states)

    def predict(self, f: np.ndarray, f_upper: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Open-loop prediction of a whole sequence from a fresh state.

        ``f`` (L, 18) and ``f_upper`` (L, n_upper) physical; returns ``(f_hat (L, 18),
        l_hat (L, 18))``. Does not touch the state used by :meth:`step`.
        """
        f = np.asarray(f, dtype=np.float64)
        u = np.asarray(f_upper, dtype=np.float64)
        if f.ndim != 2 or f.shape[1] != STATE_DIM or u.shape != (f.shape[0], self.n_upper):
            raise InvalidInput(
                f"predict expects f (L, {STATE_DIM}) and f_upper (L, {self.n_upper}), got {f.shape} and {u.shape}"
            )
        x = self._inputs(f, u).unsqueeze(0)
        with torch.no_grad():
            y, _ = self.model(x, None)
        return self._outputs(y[0])

    def __repr__(self) -> str:
        return f"LowerLayer(kind={self.kind!r}, upper={self.upper!r}, epoch={self.config.get('epoch')})"
