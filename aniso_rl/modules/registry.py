"""The world models by name: what ``model.pt`` records and ``make_world_model(name=...)`` builds.

    name            class                      configuration
    lewm            LeWorldModel               WorldModelConfig
    frozen_encoder  FrozenEncoderWorldModel    FrozenEncoderConfig (WorldModelConfig + encoder_seed)

A registered class is a :class:`~aniso_rl.modules.LatentWorldModel` (what the planners and the evaluation
call) that also has ``config_class`` (its configuration dataclass, built from a preset's fields and the
overrides by :func:`aniso_rl.training.make_world_model`), ``config`` (an instance), ``checkpoint()`` ->
``{"config": dict, "state_dict": ...}`` and ``from_checkpoint(dict)`` (what ``model.pt`` stores and loads).
Registering a name is :func:`register_world_model`; a name, once registered, keeps its class (a saved
``model.pt`` names it).

Example:
    >>> list(WORLD_MODELS)
    ['lewm', 'frozen_encoder']
    >>> world_model_class("lewm").__name__, world_model_name(world_model_class("frozen_encoder"))
    ('LeWorldModel', 'frozen_encoder')
    >>> world_model_class("dino")
    Traceback (most recent call last):
    ...
    ValueError: unknown world model 'dino'; registered world models: ['lewm', 'frozen_encoder'] (aniso_rl.modules.register_world_model adds one)
"""

from __future__ import annotations

import dataclasses
from types import MappingProxyType

from .frozen_encoder import FrozenEncoderWorldModel
from .protocol import LATENT_WORLD_MODEL_MEMBERS
from .world_model import LeWorldModel

__all__ = ["WORLD_MODELS", "register_world_model", "world_model_class", "world_model_name"]

_REGISTRY: dict[str, type] = {}
#: name -> class, read-only (a view of the registry: :func:`register_world_model` adds to it).
WORLD_MODELS: MappingProxyType[str, type] = MappingProxyType(_REGISTRY)

# What model.pt and make_world_model need of a class besides the LatentWorldModel protocol.
_STORAGE_MEMBERS = ("config_class", "checkpoint", "from_checkpoint")


def register_world_model(name: str, cls: type) -> type:
    """Register ``cls`` as world model ``name``; returns ``cls``.

    Refuses (``ValueError``) a name already registered (to another class, or this class under another name:
    one name per class, the one ``model.pt`` records) and (``TypeError``) a class without the
    :class:`~aniso_rl.modules.LatentWorldModel` members, ``config_class`` (a dataclass), ``checkpoint`` or
    ``from_checkpoint``.
    """
    if not isinstance(name, str) or not name.isidentifier():
        raise ValueError(f"a world model's name is an identifier (what model.pt records), got {name!r}")
    if not isinstance(cls, type):
        raise TypeError(f"register_world_model takes a class, got {type(cls).__name__}")
    missing = [m for m in (*LATENT_WORLD_MODEL_MEMBERS, *_STORAGE_MEMBERS) if not hasattr(cls, m)]
    if missing:
        raise TypeError(f"{cls.__name__} lacks {missing}: a world model implements aniso_rl.modules.LatentWorldModel "
                        f"({', '.join(LATENT_WORLD_MODEL_MEMBERS)}) and {', '.join(_STORAGE_MEMBERS)}")
    if not dataclasses.is_dataclass(cls.config_class):
        raise TypeError(f"{cls.__name__}.config_class must be a dataclass, got {cls.config_class!r}")
    if _REGISTRY.get(name, cls) is not cls:
        raise ValueError(f"world model {name!r} is registered already ({_REGISTRY[name].__name__})")
    other = [n for n, c in _REGISTRY.items() if c is cls and n != name]
    if other:
        raise ValueError(f"{cls.__name__} is registered already, as {other[0]!r}")
    _REGISTRY[name] = cls
    return cls


def world_model_class(name: str) -> type:
    """The class registered as ``name``; an unknown name raises ``ValueError`` listing the registered ones."""
    if not isinstance(name, str) or name not in _REGISTRY:
        raise ValueError(f"unknown world model {name!r}; registered world models: {list(_REGISTRY)} "
                         "(aniso_rl.modules.register_world_model adds one)")
    return _REGISTRY[name]


def world_model_name(model) -> str:
    """The registered name of a world model's class (``model`` a class or an instance); ``ValueError`` for
    an unregistered one (a subclass is not its parent: it may store other fields)."""
    cls = model if isinstance(model, type) else type(model)
    for name, registered in _REGISTRY.items():
        if registered is cls:
            return name
    raise ValueError(f"{cls.__name__} is not a registered world model (registered: "
                     f"{[c.__name__ for c in _REGISTRY.values()]}); register it with "
                     "aniso_rl.modules.register_world_model(name, cls)")


register_world_model("lewm", LeWorldModel)
register_world_model("frozen_encoder", FrozenEncoderWorldModel)
