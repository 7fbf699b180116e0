"""The parts of the ChatMPC loop (paper §II): plant, controller, intent extractor, updater, user.

Every component is built as ``Component(params, context)``: ``params`` is an instance of the
component's own pydantic ``Params`` model (validated from its YAML block), ``context`` holds what
was built before it (environment, plant, the controller's parameters θ). This module is the
interfaces' public face; they live in ``params``, ``world``, ``components``, ``capabilities`` and
``context`` beside it.
"""

from chatmpc_core.api.capabilities import *  # noqa: F403
from chatmpc_core.api.capabilities import __all__ as _capabilities
from chatmpc_core.api.components import *  # noqa: F403
from chatmpc_core.api.components import __all__ as _components
from chatmpc_core.api.context import Context, provide_default_builder
from chatmpc_core.api.params import Params
from chatmpc_core.api.world import *  # noqa: F403
from chatmpc_core.api.world import __all__ as _world

__all__ = ["Context", "Params", "provide_default_builder", *_capabilities, *_components, *_world]
