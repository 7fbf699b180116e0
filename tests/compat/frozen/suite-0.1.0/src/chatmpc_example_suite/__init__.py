"""One component of each kind, registered through the ``chatmpc`` entry point of this package."""

from chatmpc_core import hookimpl

from chatmpc_example_suite.components import (
    ChecklistUser,
    FlooredFactorUpdater,
    KeywordExtractor,
    PotentialField,
    SingleIntegrator,
)


@hookimpl
def register_plants(register):
    register("single_integrator", SingleIntegrator)


@hookimpl
def register_controllers(register):
    register("potential_field", PotentialField)


@hookimpl
def register_extractors(register):
    register("keywords", KeywordExtractor)


@hookimpl
def register_updaters(register):
    register("floored_factor", FlooredFactorUpdater)


@hookimpl
def register_users(register):
    register("checklist", ChecklistUser)
