"""Gymnasium environments of the sliding biped: ``biped_slide/SlidingBiped-v0``.

Importing this package registers the id with :func:`gymnasium.register`
(an entry-point string, so neither the engines nor the model load until
:func:`gymnasium.make`).  It needs the optional extra ``biped_slide[rl]``
(gymnasium).  See ``docs/gym.md`` for the spaces, the reward and the keywords.

>>> import gymnasium as gym
>>> import biped_slide.envs
>>> env = gym.make("biped_slide/SlidingBiped-v0", scenario="stand-recovery", engine="reference")
"""

from __future__ import annotations

try:
    import gymnasium
except ModuleNotFoundError as exc:  # pragma: no cover - the extra is installed in the tests
    raise ModuleNotFoundError(
        "biped_slide.envs needs gymnasium (>= 1.0): pip install 'biped_slide[rl]'", name=exc.name
    ) from None

from biped_slide.lazy import lazy_exports

#: The environment's gymnasium id.
ENV_ID = "biped_slide/SlidingBiped-v0"

_EXPORTS: dict[str, str] = {
    "SlidingBipedEnv": "biped_slide.envs.sliding_biped",
    "EnvError": "biped_slide.envs.sliding_biped",
    "ENV_KEYWORDS": "biped_slide.envs.sliding_biped",
    "BaselinePolicy": "biped_slide.envs.baseline",
    "EpisodeResult": "biped_slide.envs.baseline",
    "run_episode": "biped_slide.envs.baseline",
    "baseline_return": "biped_slide.envs.baseline",
    "baseline_table": "biped_slide.envs.baseline",
}

if ENV_ID not in gymnasium.registry:  # a second import (importlib.reload) registers nothing twice
    gymnasium.register(id=ENV_ID, entry_point="biped_slide.envs.sliding_biped:SlidingBipedEnv")

__all__ = sorted([*_EXPORTS, "ENV_ID"])
__getattr__, __dir__ = lazy_exports(__name__, _EXPORTS)
