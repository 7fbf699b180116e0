"""Environment A in MuJoCo: a sliding puck among a vase and a toy that can be pushed over.

The world is a MuJoCo scene (MJCF; the bundled ``scenes/navigation_env_a.xml`` by default): a
robot body on two slide joints (x, y) driven by force motors, and free bodies the robot may push.
Each free body named like an obstacle of the experiment's environment is put at that obstacle's
centre on ``reset`` (every obstacle needs one, unless ``place_objects`` is off); the goal marker
(site ``goal``) at the goal.

The state the controller sees is [x1, x2, v1, v2], the robot's joint positions and velocities,
and u = [a1, a2] is the commanded acceleration: the motors apply the force m·u (m the robot's
mass). The controller keeps the paper's model, the forward-Euler double integrator of
``linear_model()``; the simulator is the world, so the model is not exact any more:

* MuJoCo integrates the force continuously (``timestep`` sub-steps per Δt), so the position
  advances by v·Δt + ½·u·Δt² where the paper's model says v·Δt (0.02 m per step at |u| = 1,
  Δt = 0.2; ``model: exact`` gives the controller the zero-order-hold model instead);
* the slide joints carry viscous damping (``damping``, 1/s): the robot slows when it coasts;
* contacts: an object the robot touches pushes back, and it moves, slides or topples.

``events()`` reports what the simulator says happened: the objects the robot touched during the
last step (``collided_with``) and, per object since ``reset``, whether it was touched, how far
its base moved in the plane and whether it toppled (its up axis tilted beyond
``topple_angle_deg``; a fallen object stays toppled). ``render()`` draws the scene offscreen
with ``mujoco.Renderer`` (headless: ``MUJOCO_GL=egl``, set by default when there is no display,
or ``osmesa``); where no OpenGL context can be made it returns None and says why once in
``render_error``, and physics goes on. A step in which MuJoCo finds the simulation unstable
(a non-finite or huge control input, acceleration, position or velocity; it then zeroes the
input or resets its data itself) raises an error naming the time and the quantity, which ends
that trial with an error in the record; the next trial starts from a fresh reset.

``mujoco`` is imported only when the plant is built, so listing plugins works without it.
"""

from __future__ import annotations

import math
import os
import sys
from pathlib import Path
from typing import Literal

import numpy as np
from pydantic import Field, model_validator

from chatmpc_core import ComponentError, Params, Plant, hookimpl
from chatmpc_core.api.fields import ConfigPath

SCENE = Path(__file__).with_name("scenes") / "navigation_env_a.xml"
_UNSTABLE = {"mjWARN_BADCTRL": "control input", "mjWARN_BADQACC": "acceleration",
             "mjWARN_BADQPOS": "position", "mjWARN_BADQVEL": "velocity"}


def _import_mujoco():
    """Import MuJoCo, choosing a headless OpenGL backend first where there is no display."""
    if "mujoco" not in sys.modules and sys.platform.startswith("linux"):
        if not os.environ.get("DISPLAY") and not os.environ.get("WAYLAND_DISPLAY"):
            os.environ.setdefault("MUJOCO_GL", "egl")
    try:
        import mujoco
    except ImportError as exc:
        raise ComponentError(
            "the mujoco_navigation plant needs MuJoCo: pip install 'chatmpc[sim]' "
            f"(or pip install mujoco); {exc}", "type"
        ) from None
    return mujoco


class MujocoNavigationParams(Params):
    dt: float = Field(0.2, gt=0, description="Control step interval Δt in seconds.")
    x0: tuple[float, float, float, float] = Field(
        (-5.0, -5.0, 0.0, 0.0), description="Initial state [x1, x2, v1, v2] of the robot."
    )
    scene: ConfigPath | None = Field(
        None,
        description=(
            "MJCF file of the scene (relative to the config file); default: the bundled "
            "environment-A scene. It needs a body named ``robot`` on two slide joints (x, y) "
            "with one motor each."
        ),
    )
    model: Literal["euler", "exact"] = Field(
        "euler",
        description=(
            "The controller's model (linear_model): 'euler', the paper's forward-Euler double "
            "integrator; 'exact', its zero-order-hold discretisation (position also moves by "
            "½·u·Δt²). Neither knows the damping or the contacts."
        ),
    )
    robot: str = Field("robot", min_length=1, description="Name of the robot's body in the scene.")
    timestep: float = Field(
        0.005, gt=0, le=0.05, description="MuJoCo's physics time step (s); Δt must be a whole multiple."
    )
    damping: float = Field(
        0.1,
        ge=0,
        description="Viscous friction of the robot's slide joints, per second (force = -damping·m·v).",
    )
    topple_angle_deg: float = Field(
        45.0, gt=0, lt=180, description="An object whose up axis tilts further than this has toppled."
    )
    place_objects: bool = Field(
        True,
        description="Put every free body named like an environment obstacle at that obstacle's centre.",
    )
    camera: str = Field("overview", min_length=1, description="Scene camera that render() uses.")
    render_width: int = Field(480, ge=16, le=1280, description="Width of render()'s frames (pixels).")
    render_height: int = Field(360, ge=16, le=960, description="Height of render()'s frames (pixels).")
    shadows: bool = Field(
        False,
        description="Draw shadows in render()'s frames (about twice the time with software OpenGL).",
    )

    @model_validator(mode="after")
    def _whole_substeps(self) -> "MujocoNavigationParams":
        ratio = self.dt / self.timestep
        if abs(ratio - round(ratio)) > 1e-6 * max(ratio, 1.0):
            raise ValueError(
                f"dt ({self.dt}) must be a whole multiple of timestep ({self.timestep}); "
                f"it is {ratio:.4g} time steps"
            )
        return self


class MujocoNavigation(Plant):
    """A puck robot in a MuJoCo scene with objects that slide and topple when pushed."""

    Params = MujocoNavigationParams
    input_dim = 2

    def __init__(self, params: MujocoNavigationParams, context) -> None:
        super().__init__(params, context)
        mujoco = self._mj = _import_mujoco()
        self.dt = params.dt
        path = context.resolve(params.scene) if params.scene else SCENE
        if not Path(path).is_file():
            raise ComponentError(f"scene file not found: {path}", "scene")
        try:
            self.model = mujoco.MjModel.from_xml_path(str(path))
        except Exception as exc:  # MuJoCo's parser says which element and line
            raise ComponentError(f"MuJoCo cannot load the scene {path}: {exc}", "scene") from None
        self.model.opt.timestep = params.timestep
        vis = self.model.vis.global_  # the offscreen buffer must hold render()'s frames
        vis.offwidth = max(vis.offwidth, params.render_width)
        vis.offheight = max(vis.offheight, params.render_height)
        self.substeps = int(round(params.dt / params.timestep))
        self.data = mujoco.MjData(self.model)
        self._find_robot(mujoco)
        self._find_objects(mujoco)
        if mujoco.mj_name2id(self.model, mujoco.mjtObj.mjOBJ_CAMERA, params.camera) < 0:
            raise ComponentError(f"the scene has no camera named {params.camera!r}", "camera")
        self.A, self.B = self.linear_model()
        self._renderer = None
        self.render_error: str | None = None
        self._substep_positions = np.zeros((self.substeps + 1, 2))
        self._last_step: tuple[np.ndarray, np.ndarray] | None = None
        self.reset()

    # --- the scene -------------------------------------------------------------------------------

    def _find_robot(self, mujoco) -> None:
        m, name = self.model, self.params.robot
        body = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, name)
        if body < 0:
            raise ComponentError(f"the scene has no body named {name!r}", "robot")
        joints = [j for j in range(m.njnt) if m.jnt_bodyid[j] == body]
        slides = [j for j in joints if m.jnt_type[j] == mujoco.mjtJoint.mjJNT_SLIDE]
        axes = [np.round(m.jnt_axis[j], 6).tolist() for j in slides]
        if len(joints) != 2 or axes != [[1, 0, 0], [0, 1, 0]]:
            raise ComponentError(
                f"body {name!r} must have exactly two slide joints, along x then y "
                f"(found {len(joints)} joints, slide axes {axes})", "robot"
            )
        motors = []
        for j in slides:
            acts = [a for a in range(m.nu) if m.actuator_trntype[a] == mujoco.mjtTrn.mjTRN_JOINT
                    and m.actuator_trnid[a, 0] == j]
            if len(acts) != 1:
                raise ComponentError(
                    f"slide joint {mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_JOINT, j)!r} of "
                    f"{name!r} needs exactly one actuator (found {len(acts)})", "robot"
                )
            motors.append(acts[0])
        self.robot_body = body
        self.qpos_adr = np.array([m.jnt_qposadr[j] for j in slides])
        self.qvel_adr = np.array([m.jnt_dofadr[j] for j in slides])
        self.motors = np.array(motors)
        self.gear = np.array([m.actuator_gear[a, 0] for a in motors])
        self.mass = float(m.body_subtreemass[body])
        self.base = np.array(m.body_pos[body][:2], dtype=float)
        for dof in self.qvel_adr:
            m.dof_damping[dof] = self.params.damping * self.mass

    def _find_objects(self, mujoco) -> None:
        """The free bodies (the objects), their geoms, and where they start."""
        m = self.model
        wanted = {o.name: o.center for o in self.context.environment.obstacles}
        self.objects: list[str] = []
        self._obj_body: list[int] = []
        geom_object = np.full(m.ngeom, -1)
        for j in range(m.njnt):
            if m.jnt_type[j] != mujoco.mjtJoint.mjJNT_FREE:
                continue
            body = int(m.jnt_bodyid[j])
            name = mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_BODY, body)
            if self.params.place_objects and name in wanted:
                adr = int(m.jnt_qposadr[j])
                m.qpos0[adr:adr + 2] = wanted[name]
            geom_object[np.isin(m.geom_bodyid, self._subtree(body))] = len(self.objects)
            self.objects.append(name)
            self._obj_body.append(body)
        missing = sorted(set(wanted) - set(self.objects))
        if self.params.place_objects and missing:
            raise ComponentError(
                f"the scene has no free body for the obstacles {missing} (its objects: "
                f"{self.objects}); add one of that name, or set place_objects: false", "place_objects"
            )
        self._geom_object = geom_object
        self._robot_geoms = np.isin(m.geom_bodyid, self._subtree(self.robot_body))
        site = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_SITE, "goal")
        if site >= 0:
            m.site_pos[site][:2] = self.context.environment.goal

    def _subtree(self, root: int) -> list[int]:
        """``root`` and every body below it."""
        parent = self.model.body_parentid
        below = []
        for b in range(self.model.nbody):
            a = b
            while a != root and a != 0:
                a = int(parent[a])
            if a == root:
                below.append(b)
        return below

    # --- the plant -----------------------------------------------------------------------------

    def linear_model(self) -> tuple[np.ndarray, np.ndarray]:
        """The controller's model (``model``): the double integrator, position x[:2]."""
        dt = self.dt
        A = np.eye(4)
        A[0, 2] = A[1, 3] = dt
        B = np.zeros((4, 2))
        B[2, 0] = B[3, 1] = dt
        if self.params.model == "exact":
            B[0, 0] = B[1, 1] = dt * dt / 2
        return A, B

    def reset(self) -> np.ndarray:
        mj, m, d = self._mj, self.model, self.data
        mj.mj_resetData(m, d)
        x0 = np.asarray(self.params.x0, dtype=float)
        d.qpos[self.qpos_adr] = x0[:2] - self.base
        d.qvel[self.qvel_adr] = x0[2:]
        mj.mj_forward(m, d)
        self._start = np.array([d.xpos[b][:2] for b in self._obj_body]).reshape(-1, 2)
        n = len(self.objects)
        self._ever_contact = np.zeros(n, dtype=bool)
        self._toppled = np.zeros(n, dtype=bool)
        self._touched = np.zeros(n, dtype=bool)
        self._warnings = self._warning_counts()
        self._last_step = None
        self.x = self._state()
        return self.x.copy()

    def step(self, u: np.ndarray) -> np.ndarray:
        mj, m, d = self._mj, self.model, self.data
        u = np.asarray(u, dtype=float).reshape(2)
        x_before = self.x.copy()
        d.ctrl[self.motors] = self.mass * u / self.gear
        touched = np.zeros(len(self.objects), dtype=bool)
        self._substep_positions[0] = x_before[:2]
        for i in range(self.substeps):
            mj.mj_step(m, d)
            touched |= self._contacts()
            self._substep_positions[i + 1] = d.qpos[self.qpos_adr] + self.base
        warnings = self._warning_counts()
        bad = [what for k, what in _UNSTABLE.items() if warnings[k] > self._warnings[k]]
        if bad or not np.isfinite(d.qpos).all():
            self._warnings = warnings
            raise RuntimeError(
                f"MuJoCo found the simulation unstable at t = {d.time:.3f} s (a non-finite or huge "
                f"{' and '.join(bad) or 'state'}; MuJoCo zeroed the input or reset its data); check "
                "the input, the scene's masses, the time step and the contact settings"
            )
        self._touched = touched
        self._ever_contact |= touched
        self._toppled |= self._tilts() > math.radians(self.params.topple_angle_deg)
        self.x = self._state()
        self._last_step = (x_before, self.x.copy())
        return self.x.copy()

    def position(self, x: np.ndarray) -> np.ndarray:
        return np.asarray(x[:2], dtype=float)

    def heading(self, x: np.ndarray) -> float | None:
        """The direction of the velocity; None at rest."""
        v1, v2 = float(x[2]), float(x[3])
        return math.atan2(v2, v1) if math.hypot(v1, v2) > 1e-9 else None

    def path(self, x: np.ndarray, u: np.ndarray, x_next: np.ndarray, samples: int) -> np.ndarray:
        """The robot's positions at MuJoCo's sub-steps of the last step, resampled to ``samples``
        points (the straight segment for any other pair of states)."""
        last = self._last_step
        if last is None or not (np.array_equal(last[0], x) and np.array_equal(last[1], x_next)):
            return super().path(x, u, x_next, samples)
        pts = self._substep_positions
        s = np.linspace(0.0, len(pts) - 1, samples)
        return np.column_stack([np.interp(s, np.arange(len(pts)), pts[:, i]) for i in range(2)])

    # --- what the simulator says ---------------------------------------------------------------

    def events(self) -> dict:
        """What happened in the last step and since ``reset``, as the simulator sees it."""
        d = self.data
        moved = np.array([d.xpos[b][:2] for b in self._obj_body]).reshape(-1, 2) - self._start
        objects = {
            name: {
                "contact": bool(self._ever_contact[i]),
                "displacement_m": float(np.linalg.norm(moved[i])),
                "toppled": bool(self._toppled[i]),
            }
            for i, name in enumerate(self.objects)
        }
        return {"collided_with": [n for i, n in enumerate(self.objects) if self._touched[i]],
                "objects": objects}

    def tilt_deg(self) -> dict[str, float]:
        """How far each object's up axis leans from the vertical now, in degrees."""
        return {n: math.degrees(t) for n, t in zip(self.objects, self._tilts())}

    def _contacts(self) -> np.ndarray:
        """Which objects are in contact with the robot at this sub-step."""
        hit = np.zeros(len(self.objects), dtype=bool)
        if self.data.ncon:
            g1, g2 = self.data.contact.geom1, self.data.contact.geom2
            touched = np.concatenate([self._geom_object[g2[self._robot_geoms[g1]]],
                                      self._geom_object[g1[self._robot_geoms[g2]]]])
            hit[touched[touched >= 0]] = True
        return hit

    def _tilts(self) -> np.ndarray:
        """Angle (rad) between each object's up axis and the world's vertical."""
        zz = np.array([self.data.xmat[b][8] for b in self._obj_body])
        return np.arccos(np.clip(zz, -1.0, 1.0))

    def _state(self) -> np.ndarray:
        d = self.data
        return np.concatenate([d.qpos[self.qpos_adr] + self.base, d.qvel[self.qvel_adr]]).astype(float)

    def _warning_counts(self) -> dict[str, int]:
        w = self.data.warning
        return {k: int(w[getattr(self._mj.mjtWarning, k)].number) for k in _UNSTABLE}

    # --- frames --------------------------------------------------------------------------------

    def render(self) -> np.ndarray | None:
        """An RGB frame (H×W×3 uint8) from the scene's camera; None where OpenGL is unavailable."""
        if self.render_error is not None:
            return None
        mj, p = self._mj, self.params
        try:
            if self._renderer is None:
                self._renderer = mj.Renderer(self.model, p.render_height, p.render_width)
            self._renderer.update_scene(self.data, camera=p.camera)
            self._renderer.scene.flags[mj.mjtRndFlag.mjRND_SHADOW] = p.shadows
            return np.array(self._renderer.render(), dtype=np.uint8, copy=True)
        except Exception as exc:  # no OpenGL context: physics goes on without frames
            self.render_error = (
                f"MuJoCo cannot render ({type(exc).__name__}: {exc}); headless rendering needs "
                "MUJOCO_GL=egl (libegl1) or MUJOCO_GL=osmesa (libosmesa6)"
            )
            self._close_renderer()
            return None

    def close(self) -> None:
        """Release the renderer's OpenGL context (the model and data are freed with the plant)."""
        self._close_renderer()

    def _close_renderer(self) -> None:
        renderer, self._renderer = self._renderer, None
        if renderer is not None:
            try:
                renderer.close()
            except Exception:
                pass


@hookimpl
def register_plants(register):
    register("mujoco_navigation", MujocoNavigation)
