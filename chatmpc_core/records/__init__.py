"""A run's record: the writer, the loader, comparison, figures and video (``chatmpc replay`` runs in
``chatmpc_core.runtime``)."""

from chatmpc_core._lazy import lazy_exports

_EXPORTS = {
    "RecordError": "loader",
    "Trajectory": "loader",
    "RecordedPrompt": "loader",
    "Record": "loader",
    "load_record": "loader",
    "to_frames": "loader",
    "RECORD_FORMAT": "writer",
    "TRACKED_PACKAGES": "writer",
    "package_versions": "writer",
    "strict_json": "writer",
    "UnsafeRecordPath": "writer",
    "SafeFolder": "writer",
    "write_json_atomic": "writer",
    "RunRecord": "writer",
    "TRIAL_FIELDS": "compare",
    "UNDERSTANDING": "compare",
    "compare": "compare",
    "format_report": "compare",
    "draw": "compare",
    "draw_all": "figures",
    "trajectories": "figures",
    "theta": "figures",
}

__getattr__, __dir__ = lazy_exports(__name__, _EXPORTS)
__all__ = list(_EXPORTS)
