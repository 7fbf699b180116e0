"""What the console prints of a trial (no heavy imports: the command line loads it at start)."""

from __future__ import annotations


def trial_line(t: dict) -> str:
    """One trial's outcome on one line (the record's ``trial_end`` event or summary entry)."""
    dist = ", ".join(f"{k} {v:.2f} m" for k, v in t.get("min_clearance", {}).items())
    return (
        f"trial {t['index']}: {'reached the goal' if t['reached_goal'] else 'did not reach the goal'}"
        f"{', COLLIDED with ' + ', '.join(t['collided_with']) if t['collided'] else ''}"
        f" in {t['steps']} steps; closest to the edge of {dist}; solve {t['solve_time_ms']['median']:.2f} ms median"
        f"{'; ' + objects_text(t['objects']) if t.get('objects') else ''}"
        f"{'; ERROR: ' + t['error'] if t.get('error') else ''}"
    )


def objects_text(objects: dict) -> str:
    """What happened to each object a simulator reports: "vase toppled (moved 0.42 m), toy
    touched (moved 0.03 m), box untouched"."""
    parts = []
    for name, o in objects.items():
        moved = o.get("displacement_m") or 0.0
        what = "toppled" if o.get("toppled") else "touched" if o.get("contact") else "untouched"
        parts.append(f"{name} {what}" + (f" (moved {moved:.2f} m)" if moved >= 0.005 else ""))
    return ", ".join(parts)
