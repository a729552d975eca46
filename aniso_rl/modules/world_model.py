"""The LeWM world model assembled from TensorDict modules: encode, predict (teacher forcing), rollout.

Shape letters: B batch (environments), N candidates, T time, c context frames, H horizon (blocks),
D latent dim, A action-block dim (frameskip x raw action dim), C H W image.

* ``encoder``: pixels [.., 3, H, W] (float, ImageNet-normalised) -> embedding [.., D]
  (backbone, then the BatchNorm MLP projector).
* ``action_encoder``: action blocks [.., T, A] -> action_embedding [.., T, D].
* ``predictor``: (embedding, action_embedding) [B, T, D] -> predicted next embeddings [B, T, D]
  (the causal AdaLN-zero transformer, then ``pred_proj``).

Each is a ``TensorDictModule`` with explicit keys (``model.encoder(td)`` works on TensorDicts, and
``model.encode(x)`` on tensors). The keys are set at construction and renamed with ``set_keys``;
:class:`~aniso_rl.objectives.LeWMLoss` trains through these modules and renames them with its own
``set_keys``, so the loss and the model always read and write the same keys. ``rollout`` is the
batched autoregressive rollout used for planning: it feeds at most the last ``history`` latents to
the predictor, computes tokens shared by all candidates (context frames with executed actions) once
per environment, and reuses keys/values (KV cache) while the window grows; it equals recomputing
every window from scratch (``use_cache=False``).
"""

from __future__ import annotations

from dataclasses import asdict
from typing import ClassVar

import torch
from tensordict.nn import TensorDictModule
from tensordict.utils import NestedKey, unravel_key
from torch import Tensor, nn

from .. import keys
from ..validation import check_finite_tensors
from .action_encoders import ActionEncoder
from .config import PRESETS, WorldModelConfig, world_model_config
from .encoders import CNNEncoder, MLPProjector, ViTEncoder
from .lewm_layout import load_world_model_from_lewm
from .predictors import ARPredictor, KVCache, PreparedModulation, fast_paths_enabled

__all__ = ["WorldModelConfig", "PRESETS", "world_model_config", "LeWorldModel", "PixelEncoder", "LatentPredictor",
           "make_backbone"]


def _time_window(modulation: Tensor | PreparedModulation, start: int, stop: int | None = None):
    """Time steps ``start .. stop - 1`` of a raw ``[B, T, 6 D]`` or a prepared modulation."""
    if isinstance(modulation, PreparedModulation):
        return modulation.window(start, stop)
    return modulation[:, start:stop]


def make_backbone(cfg: WorldModelConfig) -> nn.Module:
    """The encoder backbone of ``cfg``, freshly initialised from the global RNG: a :class:`ViTEncoder`
    (``encoder="vit"``) or a :class:`CNNEncoder`, [.., 3, S, S] -> [.., encoder_dim].

    Example:
        >>> type(make_backbone(world_model_config("smoke"))).__name__
        'CNNEncoder'
    """
    if cfg.encoder == "vit":
        return ViTEncoder(cfg.image_size, cfg.patch_size, cfg.encoder_dim, cfg.encoder_depth, cfg.encoder_heads,
                          cfg.encoder_mlp_dim)
    return CNNEncoder(cfg.image_size, cfg.cnn_width, cfg.cnn_depth, cfg.encoder_dim)


class PixelEncoder(nn.Module):
    """backbone (ViT CLS token or CNN) followed by the projector: [.., 3, H, W] -> [.., D]."""

    def __init__(self, backbone: nn.Module, projector: nn.Module):
        super().__init__()
        self.backbone, self.projector = backbone, projector

    def forward(self, pixels: Tensor) -> Tensor:
        if pixels.dtype == torch.uint8:
            raise TypeError("the encoder takes float, normalised pixels [.., 3, H, W]; convert uint8 frames "
                            "with aniso_rl.envs.pixels.to_model_pixels first")
        return self.projector(self.backbone(pixels))


class LatentPredictor(nn.Module):
    """ARPredictor followed by ``pred_proj``: (z, a) [B, T, D] -> predicted z_{t+1} [B, T, D]."""

    def __init__(self, transformer: ARPredictor, pred_proj: nn.Module):
        super().__init__()
        self.transformer, self.pred_proj = transformer, pred_proj

    def forward(self, z: Tensor, a: Tensor) -> Tensor:
        return self.pred_proj(self.transformer(z, a))


class LeWorldModel(nn.Module):
    """LeWM's JEPA world model: encoder + projector, action encoder, AdaLN predictor + pred_proj.

    Args:
        config: a :class:`WorldModelConfig` (``world_model_config("paper" | "cpu" | "smoke")``).
        pixel_key, action_key, embedding_key, action_embedding_key, predicted_key: TensorDict keys of
            the three TensorDictModules (``encoder``: pixels -> embedding, ``action_encoder``: action ->
            action_embedding, ``predictor``: (embedding, action_embedding) -> predicted); renamed later
            with :meth:`set_keys` (``LeWMLoss.set_keys`` does it for its model).

    Checkpoints are ``{"config": asdict(config), "state_dict": model.state_dict()}``
    (:meth:`checkpoint` / :meth:`from_checkpoint`, loadable with ``torch.load(weights_only=True)``).

    The first :class:`~aniso_rl.modules.LatentWorldModel` (``encode``, ``rollout``, ``latent_dim``,
    ``history``, ``action_dim``, ``image_size``: what the planners and the evaluation use), registered as
    ``"lewm"`` in :data:`~aniso_rl.modules.WORLD_MODELS`. A subclass with another configuration sets
    :attr:`config_class` (a :class:`WorldModelConfig` subclass), which :meth:`from_checkpoint` builds.

    Example:
        >>> model = LeWorldModel(world_model_config("smoke")).eval()
        >>> z = model.encode(torch.randn(2, 4, 3, 32, 32))
        >>> z.shape
        torch.Size([2, 4, 32])
        >>> model.rollout(z[:, :1], torch.randn(2, 7, 5, 10)).shape  # 7 candidates, horizon 5
        torch.Size([2, 7, 5, 32])
        >>> model.set_keys(embedding="z")  # the encoder writes it, the predictor reads it
        >>> model.encoder.out_keys, model.predictor.in_keys
        (['z'], ['z', 'action_embedding'])
    """

    #: the configuration dataclass of this class (:meth:`from_checkpoint` and ``make_world_model`` build it)
    config_class: ClassVar[type[WorldModelConfig]] = WorldModelConfig

    def __init__(
        self,
        config: WorldModelConfig | None = None,
        *,
        pixel_key=keys.PIXELS,
        action_key=keys.ACTION,
        embedding_key=keys.EMBEDDING,
        action_embedding_key=keys.ACTION_EMBEDDING,
        predicted_key=keys.PREDICTED_EMBEDDING,
    ):
        super().__init__()
        cfg = config or WorldModelConfig()
        self.config = cfg
        # Low-precision copies of the predictor blocks for planning (not parameters, not in the state_dict).
        self._compute_copies: dict[torch.dtype, tuple] = {}
        backbone = make_backbone(cfg)  # first: the global RNG draws in the order of LeWM's construction
        d = cfg.latent_dim
        self.encoder = TensorDictModule(
            PixelEncoder(backbone, MLPProjector(cfg.encoder_dim, cfg.projector_hidden, d)),
            in_keys=[pixel_key], out_keys=[embedding_key],
        )
        self.action_encoder = TensorDictModule(
            ActionEncoder(cfg.action_dim, d, cfg.action_hidden, cfg.action_conv_dim),
            in_keys=[action_key], out_keys=[action_embedding_key],
        )
        transformer = ARPredictor(d, cfg.predictor_depth, cfg.predictor_heads, cfg.predictor_dim_head,
                                  cfg.predictor_mlp_dim, cfg.dropout, cfg.history)
        self.predictor = TensorDictModule(
            LatentPredictor(transformer, MLPProjector(d, cfg.projector_hidden, d)),
            in_keys=[embedding_key, action_embedding_key], out_keys=[predicted_key],
        )

    # ---- tensor API (the LatentWorldModel protocol) ------------------------------------------------
    @property
    def latent_dim(self) -> int:
        """D."""
        return self.config.latent_dim

    @property
    def history(self) -> int:
        """The predictor's context length (positional slots)."""
        return self.config.history

    @property
    def action_dim(self) -> int:
        """A, the action-block size the action encoder takes (frameskip x raw action dim)."""
        return self.config.action_dim

    @property
    def image_size(self) -> int:
        """S: :meth:`encode` takes ``[.., 3, S, S]``."""
        return self.config.image_size

    def encode(self, pixels: Tensor) -> Tensor:
        """[.., 3, H, W] normalised float pixels -> [.., D]."""
        return self.encoder.module(pixels)

    def encode_actions(self, actions: Tensor) -> Tensor:
        """[.., T, A] z-scored action blocks -> [.., T, D]."""
        return self.action_encoder.module(actions)

    def predict(self, embeddings: Tensor, action_embeddings: Tensor) -> Tensor:
        """Teacher forcing: [B, T, D] latents and action embeddings (T <= history) -> [B, T, D], where
        output t predicts z_{t+1} from tokens <= t."""
        return self.predictor.module(embeddings, action_embeddings)

    def rollout(
        self,
        embeddings: Tensor,
        actions: Tensor,
        context_actions: Tensor | None = None,
        *,
        use_cache: bool = True,
        compute_dtype: torch.dtype | None = None,
    ) -> Tensor:
        """Autoregressive rollout of candidate action blocks from real context latents.

        Args:
            embeddings: context latents z_0 .. z_{c-1} [B, c, D] (LeWM plans from c = 1 real frame).
            actions: candidate action blocks [B, H, A] or [B, N, H, A]; block i is applied after the
                latest frame: token (z_{c-1}, a_0) predicts z_c, and so on.
            context_actions: the executed blocks between context frames [B, c-1, A] (needed if c > 1).
            use_cache: reuse keys/values while the window grows (exact); ``False`` recomputes every
                window from scratch (the reference computation, kept for tests and benchmarks).
            compute_dtype: run the predictor's transformer blocks in this dtype (``torch.bfloat16`` on
                CUDA / AMX CPUs: a cached low-precision copy of the blocks, refreshed when the weights
                change); the action encoder, the final LayerNorm, ``pred_proj`` and the returned latents
                stay float32, so costs computed from them are fp32 sums.

        Returns:
            predicted latents z_c .. z_{c+H-1}: [B, H, D] or [B, N, H, D].
        """
        if embeddings.ndim != 3:
            raise ValueError(f"embeddings must be [B, c, D], got {tuple(embeddings.shape)}")
        squeeze = actions.ndim == 3
        if squeeze:
            actions = actions.unsqueeze(1)
        if actions.ndim != 4 or actions.shape[0] != embeddings.shape[0]:
            raise ValueError(f"actions must be [B, H, A] or [B, N, H, A] with B = {embeddings.shape[0]}, "
                             f"got {tuple(actions.shape)}")
        b, c, d = embeddings.shape
        n, horizon = actions.shape[1], actions.shape[2]
        if c > 1 and (context_actions is None or context_actions.shape[:2] != (b, c - 1)):
            raise ValueError(f"{c} context frames need context_actions [B={b}, {c - 1}, A]")
        h = self.history
        transformer, proj = self.predictor.module.transformer, self.predictor.module.pred_proj
        blocks = self._compute_copy(transformer, compute_dtype)
        cdtype = compute_dtype or embeddings.dtype
        act_encoder = self.action_encoder.module
        act_emb = act_encoder.inference(actions).reshape(b * n, horizon, d)  # [BN, H, D]
        # Each action token's AdaLN modulation once per rollout (a token is in up to `history` windows).
        # prepared (contiguous parts, 1 + scale) unless the reference kernels are asked for
        prepared = fast_paths_enabled()
        act_mod = blocks.modulations(act_emb.to(cdtype), prepared=prepared)  # per block [BN, H, 6D] or 6 x [BN, H, D]
        # Shared tokens (z_j, executed a_j), j < c-1: only the last h-1 can ever be in a window.
        n_shared = min(c - 1, h - 1)
        shared_z = embeddings[:, c - 1 - n_shared : c - 1].to(cdtype)
        shared_mod = (blocks.modulations(act_encoder.inference(context_actions)[:, c - 1 - n_shared :].to(cdtype),
                                         prepared=prepared)
                      if n_shared else None)
        # Per-candidate tokens, the first is the latest real frame with candidate block 0.
        cand_z = [embeddings[:, c - 1].repeat_interleave(n, dim=0).to(cdtype)]
        outputs = []
        cache: KVCache | None = None
        cache_start = cache_len = -1
        for i in range(horizon):
            total = n_shared + i + 1  # tokens so far (shared + candidate)
            start = max(0, total - h)
            if use_cache and cache is not None and cache_start == start and cache_len == total - start - 1:
                y, cache = blocks(cand_z[-1].unsqueeze(1), None, past=cache, return_cache=True, final_norm=False,
                                  modulations=[_time_window(m, i, i + 1) for m in act_mod])
            else:
                y, cache = self._window(blocks, shared_z, shared_mod, cand_z, act_mod, start, n_shared, i, n)
            cache_start, cache_len = start, total - start
            # Final LayerNorm and projector in the latents' dtype (fp32): the planner ranks candidates by
            # sums over these, and bf16's 8-bit mantissa would blur cost differences of 1e-4 relative.
            z_next = proj.inference(transformer.norm(y[:, -1].to(embeddings.dtype)))  # [BN, D]
            outputs.append(z_next)
            cand_z.append(z_next.to(cdtype))
        out = torch.stack(outputs, dim=1).reshape(b, n, horizon, d)
        return out.squeeze(1) if squeeze else out

    def _compute_copy(self, transformer: nn.Module, dtype: torch.dtype | None) -> nn.Module:
        """``transformer`` itself, or its cached copy in ``dtype`` (rebuilt when any weight changed)."""
        if dtype is None or dtype == next(transformer.parameters()).dtype:
            return transformer
        version = tuple((p.data_ptr(), p._version, p.device) for p in transformer.parameters())
        cached = self._compute_copies.get(dtype)
        if cached is None or cached[0] != version:
            import copy

            # built outside inference mode even when the first caller plans inside it (a collector): its
            # weights must stay usable by a later rollout with autograd on (cem_grad's descent after its CEM)
            with torch.inference_mode(False), torch.no_grad():
                low = copy.deepcopy(transformer).to(dtype).eval()
            cached = self._compute_copies[dtype] = (version, low)
        return cached[1]

    @staticmethod
    def _window(blocks, shared_z, shared_mod, cand_z, act_mod, start, n_shared, i, n):
        """Compute the window of tokens [start, n_shared + i] from scratch; shared tokens once per env."""
        past = None
        if start < n_shared:  # leading shared tokens: batch B, then broadcast their cache to B*N
            _, past = blocks(shared_z[:, start:], None, modulations=[_time_window(m, start) for m in shared_mod],
                             return_cache=True, final_norm=False)
            past = [tuple(t.repeat_interleave(n, dim=0) for t in kv) for kv in past]
        first = max(0, start - n_shared)  # first candidate token in the window
        z = torch.stack(cand_z[first : i + 1], dim=1)
        # only the last token's output is read (the next latent): the last block skips the others'
        return blocks(z, None, past=past, return_cache=True, final_norm=False, last_only=True,
                      modulations=[_time_window(m, first, i + 1) for m in act_mod])

    # ---- TensorDict API ----------------------------------------------------------------------------
    def forward(self, tensordict):
        """Encode pixels and actions of a [B, T] TensorDict (writes embedding and action_embedding)."""
        return self.action_encoder(self.encoder(tensordict))

    def tensordict_keys(self) -> dict[str, NestedKey]:
        """The keys the modules read and write: ``pixels``, ``action``, ``embedding``,
        ``action_embedding``, ``predicted_embedding`` (the names of :meth:`set_keys`)."""
        return {"pixels": self.encoder.in_keys[0], "action": self.action_encoder.in_keys[0],
                "embedding": self.encoder.out_keys[0], "action_embedding": self.action_encoder.out_keys[0],
                "predicted_embedding": self.predictor.out_keys[0]}

    def set_keys(
        self,
        *,
        pixels: NestedKey | None = None,
        action: NestedKey | None = None,
        embedding: NestedKey | None = None,
        action_embedding: NestedKey | None = None,
        predicted_embedding: NestedKey | None = None,
    ) -> None:
        """Rename the TensorDict keys of the three modules (``None``: keep the current key).

        One name per key: the embedding key is the encoder's output and the predictor's first input,
        the action-embedding key the action encoder's output and the predictor's second input.
        """
        given = {"pixels": pixels, "action": action, "embedding": embedding, "action_embedding": action_embedding,
                 "predicted_embedding": predicted_embedding}
        new = {name: unravel_key(key) for name, key in self.tensordict_keys().items()}
        new.update({name: unravel_key(key) for name, key in given.items() if key is not None})
        self.encoder.in_keys, self.encoder.out_keys = [new["pixels"]], [new["embedding"]]
        self.action_encoder.in_keys, self.action_encoder.out_keys = [new["action"]], [new["action_embedding"]]
        self.predictor.in_keys = [new["embedding"], new["action_embedding"]]
        self.predictor.out_keys = [new["predicted_embedding"]]

    # ---- parameters and checkpoints ----------------------------------------------------------------
    def parameter_counts(self) -> dict[str, int]:
        """Parameters per component, grouped as in LeWM's report."""
        def count(m):
            return sum(p.numel() for p in m.parameters())
        enc, pred = self.encoder.module, self.predictor.module
        return {
            "encoder": count(enc.backbone),
            "predictor": count(pred.transformer),
            "projectors": count(enc.projector) + count(pred.pred_proj),
            "action_encoder": count(self.action_encoder),
            "total": count(self),
        }

    def checkpoint(self) -> dict:
        return {"config": asdict(self.config), "state_dict": self.state_dict()}

    @classmethod
    def from_checkpoint(cls, checkpoint: dict, **kwargs) -> "LeWorldModel":
        """The model of :meth:`checkpoint`'s dict (its config built as :attr:`config_class`); a ``ValueError``
        naming any NaN / inf parameter or buffer."""
        check_finite_tensors(checkpoint["state_dict"], f"{cls.__name__}.from_checkpoint")
        model = cls(cls.config_class(**checkpoint["config"]), **kwargs)
        model.load_state_dict(checkpoint["state_dict"])
        return model

    @classmethod
    def from_lewm_state_dict(cls, state_dict, config=None, *, prefix: str | None = None, **kwargs) -> "LeWorldModel":
        """A model (in ``eval()`` mode) holding a LeWM checkpoint's weights: ``weights.pt`` of LeWM's
        reference code or of stable-worldmodel (or its Lightning checkpoint). ``config``: a
        :class:`WorldModelConfig`, the run's ``config.json`` mapping, or ``None`` (read from the shapes).
        See :mod:`aniso_rl.modules.lewm_checkpoint` (``load_lewm_world_model`` is this for ``LeWorldModel``)."""
        return load_world_model_from_lewm(cls, state_dict, config, prefix=prefix, **kwargs)
