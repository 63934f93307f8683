# ---
# jupyter:
#   jupytext:
#     formats: py:percent
#     text_representation:
#       extension: .py
#       format_name: percent
# ---

# %% [markdown]
# # Tutorial 5: the digging scene
#
# Rey Sec. 6: a KUKA iiwa scoops gravel with a shovel. The policy is a GMR of the
# teacher's demonstrations with inputs [x1, x2] (the shovel's TCP, the centre of its
# blade floor, in the vertical task plane), outputs the velocity, the pitch rate omega
# and a stiffness s (Rey Eq. (36)); the reference integrator gives [x1, x2, phi]^ref
# (Eq. (37)-(38)); `CartesianImpedanceController` (tutorial 4) drives the arm; the shovel hangs on a
# weld whose reaction force is the F/T sensor that weighs the payload. The cost of
# an episode is Rey Eq. (35): the gravel term W_target - W (W the collected
# payload weight, see `ERRATA.md`), the distance to the goal, the interaction
# force, the stiffness and the accelerations.
#
# Here we load the scene, run one episode of the demonstrated policy, report the
# payload and the cost, and record the episode as a self-contained HTML page
# (a Meshcat recording: three.js, the scene and the animation in one file).
#
# Two sizes:
#
# - `DSRL_TUTORIAL_QUICK=1` (what the test suite runs): the *smoke* scene of the
#   tests, `digging_scenario_smoke.yaml`: 10 pebbles, a 1 s episode (the start of
#   the scoop), a gravel bed settled here in under a second;
# - otherwise the shipped scene of the paper's experiments: 120 pebbles, the full
#   15 s scoop, a shipped settled bed (about 20-40 s of simulation).
#
# Outputs go to `runs/tutorials/05_digging_scene/` (parent folder:
# `DSRL_TUTORIAL_OUT`).

# %%
import json
import os
from pathlib import Path

import matplotlib
import numpy as np
from pydrake.geometry import Rgba, Sphere
from pydrake.math import RigidTransform

from dsrl_drake.evaluation import blade_points, deepest, phase_means
from dsrl_drake.learning import payload_weight
from dsrl_drake.policies import GmrPolicy
from dsrl_drake.resources import resource_path
from dsrl_drake.scenarios.digging import (
    DEFAULT_CONFIG_PATH,
    SMOKE_CONFIG_PATH,
    DiggingBackend,
    bed_surface_profile,
    initial_policy,
    load_beds,
    load_digging_config,
    settle_bed,
)
from dsrl_drake.scenarios.models import SHOVEL_BLADE_BOTTOM
from dsrl_drake.viz import (
    add_polyline,
    record_html,
    record_marker,
    set_perspective_view,
    start_meshcat,
    static_html_summary,
)

matplotlib.use("Agg")  # figures are written as PNG files
import matplotlib.pyplot as plt  # noqa: E402

QUICK = os.environ.get("DSRL_TUTORIAL_QUICK", "") not in ("", "0")
OUT = Path(os.environ.get("DSRL_TUTORIAL_OUT", "runs/tutorials")) / "05_digging_scene"
OUT.mkdir(parents=True, exist_ok=True)

# %% [markdown]
# ## The scene and the policy
#
# A scene config (YAML) states the plant (Drake's `MultibodyPlantConfig`: 5 ms
# steps, hydroelastic contact, SAP), the model directives (iiwa, shovel, gravel
# box), the pebbles, the episode (start, goal, duration), the controller gains and
# the cost weights; `load_digging_config` types and checks it. `initial_policy`
# fits the GMR to the shipped teacher demonstrations with a uniform stiffness s0
# (Rey Sec. 6 starts from s0 = 150 N/m or 400 N/m).

# %%
cfg = load_digging_config(SMOKE_CONFIG_PATH if QUICK else DEFAULT_CONFIG_PATH)
s0 = 250.0 if QUICK else 150.0
policy = initial_policy(cfg, s0)
print(f"scene {cfg.name!r}: {cfg.gravel.count} pebbles, {cfg.episode.duration:g} s episode "
      f"({cfg.n_steps} steps of {1e3 * cfg.dt:g} ms); W_target = {cfg.target_payload:.2f} N")
print(policy)

# %% [markdown]
# ## A gravel bed
#
# A *bed* is the settled state of every pebble (positions, velocities), stored so
# that each rollout starts from the same gravel. The shipped scene lists five
# settled beds; the smoke scene lists none, so we settle one (the pebbles are
# dropped on a seeded grid and simulated until they rest).

# %%
if cfg.beds:
    bed = load_beds(cfg.beds[:1], cfg)[0]
else:
    bed = settle_bed(cfg, seed=0)
print(f"bed {bed.name!r}: {bed.count} pebbles, surface {1e3 * bed.surface:.1f} mm above "
      "the box floor")

# %% [markdown]
# ## One episode, recorded for Meshcat
#
# `DiggingBackend` builds the Diagram once (`build_digging_diagram`) and runs
# rollouts on it: `run(thetas)` resets the Context per rollout (theta, the bed, the
# arm at rest at its start) and returns a `TrajectoryBatch` in the goal-centred task
# frame, with the F/T weld wrench in `extras`. theta = `policy.theta` (zeros) is the
# demonstrated policy.
#
# `record_html` runs the simulation with a Meshcat visualizer recording every frame
# and writes `Meshcat.StaticHtml()`: a page that replays the episode in any browser,
# no server needed. `start_meshcat` serves Meshcat on localhost only; port 0 picks
# a free port. While this process (or the notebook's kernel) runs, the same scene
# and animation are live at the printed URL.
#
# `decorate` adds what the replay does not show by itself, in the task plane
# (projected onto the front face of the gravel box): **blue** the reference path
# [x1, x2]^ref, **red** the measured path of the TCP, **green** the goal, and
# two markers moving along both paths.

# %%
meshcat = start_meshcat(0)
print("Meshcat (live while this runs):", meshcat.web_url())
FRONT_Y = -0.175                      # m: world y of the box's front face, camera side
BLUE, RED, GREEN = (0.15, 0.35, 0.95, 1.0), (0.9, 0.2, 0.1, 1.0), (0.1, 0.7, 0.2, 1.0)
run = {}


def build(mc):
    run["backend"] = DiggingBackend(run["policy"], cfg, [bed], meshcat=mc)
    return run["backend"]


def simulate(backend):
    run["batch"] = backend.run(run["policy"].theta[None])
    return run["batch"]


def decorate(mc, batch, fps):
    goal = run["backend"].handle.goal                     # world [x1, x2, phi]
    measured = batch.x[0, 0] + goal                       # back to the world frame
    reference = batch.extras["xi_ref"][0, 0] + goal
    t = np.arange(measured.shape[0]) * batch.dt
    add_polyline(mc, "/tutorial/reference", reference[:, :2], rgba=BLUE, width=3.0,
                 z=FRONT_Y, plane="xz")
    add_polyline(mc, "/tutorial/measured", measured[:, :2], rgba=RED, width=3.0,
                 z=FRONT_Y, plane="xz")
    mc.SetObject("/tutorial/goal", Sphere(0.012), Rgba(*GREEN))
    mc.SetTransform("/tutorial/goal", RigidTransform([goal[0], FRONT_Y, goal[1]]))
    for name, path, colour in (("reference_marker", reference, BLUE),
                               ("measured_marker", measured, RED)):
        record_marker(mc, f"/tutorial/{name}", t, path[:, :2], radius=0.008, rgba=colour,
                      fps=fps, z=FRONT_Y, plane="xz")


run["policy"] = policy
html_path = record_html(build, simulate, OUT / "digging_episode.html", meshcat=meshcat,
                        decorate=decorate, view=set_perspective_view)
batch, backend = run["batch"], run["backend"]
assert not batch.failed[0], backend.last_reasons
page = static_html_summary(html_path.read_text())
print(f"wrote {html_path}: {len(page['objects'])} objects, {page['n_frames']} frames "
      f"({page['duration']} s at {page['fps']} fps)")

# %% [markdown]
# ## Payload and cost
#
# The payload W is the weld's vertical force averaged over the last
# `payload_window` of the episode, minus the empty shovel's weight, clipped at 0
# (`payload_weight`, the reading behind Rey Eq. (35)'s gravel term). The
# backend's `task` is the scene's Rey Eq. (35); `cost(batch).totals()` gives each
# component for each rollout. The 1 s smoke episode is only the start of the scoop:
# the shovel is still far from the goal (a large goal term) and still moving, so its
# W is a reading of the weld, not yet a weighed load. The full 15 s episode ends at
# rest at the goal; there the demonstrated policy at s0 = 150 N/m collects about
# 40-70 % of W_target, depending on the bed (README, digging results).

# %%
payload = float(payload_weight(batch.extras["wrench"], batch.extras["empty_weight"],
                               cfg.payload_window_steps)[0, 0])
costs = {name: float(value[0]) for name, value in backend.task.cost(batch).totals().items()}
total = sum(costs.values())
stiffness = float(batch.stiffness[0, 0].mean())
print(f"payload W = {payload:.3f} N of W_target = {cfg.target_payload:.2f} N "
      f"({100 * payload / cfg.target_payload:.0f} %)")
print("cost components (Rey Eq. (35)):", {k: round(v, 4) for k, v in costs.items()})
print(f"mean applied stiffness {stiffness:.1f} N/m; simulated {cfg.episode.duration:g} s in "
      f"{float(batch.extras['wall_time'][0, 0]):.1f} s")
summary = {"scene": cfg.name, "bed": bed.name, "payload_N": payload,
           "target_payload_N": cfg.target_payload, "costs": costs, "total": total,
           "mean_stiffness": stiffness, "html": str(html_path)}
(OUT / "digging_episode.json").write_text(json.dumps(summary, indent=2))
print("wrote", OUT / "digging_episode.json")

# %% [markdown]
# ## A learned policy: what PI² changed
#
# The pre-registered study of Rey Sec. 6 (`experiments/fig16_17_digging.py`, README
# "Digging") refines the trajectory *and* the stiffness of this policy with PI^BB
# (ten updates of eight rollouts from s0 = 150 N/m). One learned policy ships with
# the package, `data/digging/learned_s0_150_seed0.npz`: the final policy of the run
# directory `results/fig16_17_digging/runs/s0_150_seed0` of a checkout (the same
# file; from a checkout, `RunDir.open(that).policy("final")` loads it, `dsrl dig
# --run that` runs it live in Meshcat and `dsrl replay that` records it). We record
# its episode on the same bed as above, `digging_episode_learned.html`.
#
# The stiffness is an output of the GMR, so it is a *field* over the task plane,
# Rey Eq. (36): `policy.predict(x)["stiffness"]` at `x = [x1, x2] - goal`. Below, the
# learned field next to the demonstrated one, with the bed's surface
# (`bed_surface_profile`: each bin's highest pebble top) and the TCP paths of one
# episode of each policy on the same bed. Where the blade is below the surface it
# pushes gravel: `blade_points` puts the bottom face of the blade floor
# (`SHOVEL_BLADE_BOTTOM`, heel to tip, in the TCP frame) in the task plane from the
# logged pose [x1, x2, phi], `deepest` gives its depth below the surface, and
# `phase_means` the stiffness before the blade enters the gravel, from entry to exit,
# and after (the study's `profile` stage does it over every seed and bed). With
# `DSRL_TUTORIAL_QUICK=1` this runs on the smoke scene: its 1 s episode ends before
# the scoop, and the "demonstrated" field is the smoke scene's fit at s0 = 150 N/m.

# %%
learned = GmrPolicy.load(resource_path("data", "digging", "learned_s0_150_seed0.npz"))
demonstrated = initial_policy(cfg, 150.0)
run["policy"] = learned                 # the same recording, with the learned policy
learned_html = record_html(build, simulate, OUT / "digging_episode_learned.html",
                           meshcat=meshcat, decorate=decorate, view=set_perspective_view)
learned_batch, learned_backend = run["batch"], run["backend"]
assert not learned_batch.failed[0], learned_backend.last_reasons
print("wrote", learned_html)
demo_batch = batch if s0 == 150.0 else \
    DiggingBackend(demonstrated, cfg, [bed]).run(demonstrated.theta[None])

goal = np.asarray(cfg.episode.goal, float)
x1, x2 = np.meshgrid(np.linspace(0.40, 0.90, 101), np.linspace(0.0, 0.30, 61))
grid = np.stack([x1, x2], axis=-1) - goal[:2]
fields = {name: p.predict(grid)["stiffness"][..., 0]
          for name, p in (("demonstrated policy (s0 = 150 N/m)", demonstrated),
                          ("learned policy (PI^BB, 10 updates)", learned))}
surface = bed_surface_profile(bed, cfg)
fig, axes = plt.subplots(1, 2, figsize=(11, 3.8), sharey=True, constrained_layout=True)
vmax = max(float(np.max(f)) for f in fields.values())
profiles = {}
for ax, (name, field), b in zip(axes, fields.items(), (demo_batch, learned_batch)):
    im = ax.pcolormesh(x1, x2, field, vmin=0, vmax=vmax, cmap="viridis", shading="auto")
    ax.stairs(surface["heights"], surface["edges"], color="w", lw=1.5,
              label="bed surface (start)")
    pose = b.x[0, 0, :-1] + goal                      # [x1, x2, phi] at steps 0..n-1
    ax.plot(pose[:, 0], pose[:, 1], color="C3", lw=1.5, label="TCP path")
    ax.plot(*goal[:2], "o", color="C2", label="goal")
    ax.set(title=f"stiffness field: {name}", xlabel="x1 (m)", aspect="equal")
    floor = surface["floor_z"]
    depth = deepest(blade_points(pose, SHOVEL_BLADE_BOTTOM), surface["edges"],
                    surface["heights"] - floor, floor_z=floor)
    profiles[name] = phase_means(b.stiffness[0, 0, :, 0][None], depth[None])
axes[0].set_ylabel("x2 (m)")
axes[0].legend(fontsize=7, loc="upper left")
fig.colorbar(im, ax=axes, label="stiffness output s(x) (N/m)")
fig.savefig(OUT / "stiffness_field.png", dpi=110)
plt.close(fig)
print("wrote", OUT / "stiffness_field.png")
for name, ph in profiles.items():
    print(f"{name}: stiffness before the gravel {ph['approach'][0]:.0f} N/m, from entry to "
          f"exit {ph['in_gravel'][0]:.0f} N/m (blade in the gravel "
          f"{100 * ph['fraction_in'][0]:.0f} % of the episode)")
learned_payload = float(payload_weight(learned_batch.extras["wrench"],
                                       learned_batch.extras["empty_weight"],
                                       cfg.payload_window_steps)[0, 0])
learned_total = float(sum(v[0] for v in learned_backend.task.cost(learned_batch)
                          .totals().values()))
print(f"learned policy on this bed: payload {learned_payload:.3f} N, total cost "
      f"{learned_total:.3f}")

# The key numbers (the test suite checks them):
print(f"payload_N = {payload:.6g}")
print(f"target_payload_N = {cfg.target_payload:.6g}")
print(f"total_cost = {total:.6g}")
print(f"n_frames = {page['n_frames']}")
print(f"learned_total_cost = {learned_total:.6g}")
print(f"learned_mean_stiffness = {float(learned_batch.stiffness[0, 0].mean()):.6g}")
