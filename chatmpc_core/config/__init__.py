"""Reading configs: safe YAML with locations, composition and overrides, the schema, the plugin
registry and the one component builder (experiments are assembled in ``chatmpc_core.runtime``)."""

from chatmpc_core._lazy import lazy_exports

_EXPORTS = {
    "Location": "loading",
    "PathKey": "loading",
    "ALLOW_PATH_ENV": "loading",
    "packaged_config_roots": "loading",
    "extra_roots": "loading",
    "allowed_roots": "loading",
    "folder_roots": "loading",
    "load_raw": "loading",
    "resolve_config_path": "loading",
    "merge": "loading",
    "apply_overrides": "loading",
    "problems_from": "loading",
    "validate_top": "loading",
    "validate_params": "loading",
    "load_config": "loading",
    "ObstacleConfig": "schema",
    "EnvironmentConfig": "schema",
    "RuntimeConfig": "schema",
    "OutputConfig": "schema",
    "ComponentBlock": "schema",
    "ExperimentConfig": "schema",
    "RawConfig": "yaml_reading",
    "MAX_FILE_BYTES": "yaml_reading",
    "MAX_DEPTH": "yaml_reading",
    "MAX_ALIASES": "yaml_reading",
    "MAX_VALUES": "yaml_reading",
    "read_text": "yaml_reading",
    "parse_yaml": "yaml_reading",
    "read_yaml": "yaml_reading",
    "ENTRY_POINT_GROUP": "registry",
    "KINDS": "registry",
    "HOOKS": "registry",
    "TEST_PLUGINS": "registry",
    "Entry": "registry",
    "Failure": "registry",
    "Registry": "registry",
    "owner_of": "registry",
    "load_registry": "registry",
    "Locator": "builder",
    "ComponentBuilder": "builder",
    "describe": "builder",
    "default_builder": "builder",
}

__getattr__, __dir__ = lazy_exports(__name__, _EXPORTS)
__all__ = list(_EXPORTS)
