"""The offline interpreter: language intents with no model and no network.

See :class:`OfflineInterpreter` for what it understands; it is the default producer of
every intent and the fallback when a language model fails.
"""

from gptally.offline.interpreter import Cue, OfflineGptFactor, OfflineInterpreter, OfflineRoute

__all__ = ["Cue", "OfflineGptFactor", "OfflineInterpreter", "OfflineRoute"]
