"""The paper's ablation study in simulation (Liu et al., Sec. IV-A, Tables I and II).

For every category, instance and trial, a scene is drawn from the trial's seed: the object's
position and yaw on the table (as every simulated scene), and a camera viewpoint (distance,
elevation, azimuth and roll of the wrist camera looking at the table, reached by IK). One frame
is captured and the object extracted; the grounder names the regions; the grasp back end
proposes candidates once; then every method chooses from those same candidates:

* ``A1``: no regions (the best-spread pair of grasps, one of the two by a coin);
* ``A2``: the person's region only (every grasp outside G_human, ranked);
* ``A3``: both regions (G_robot, ranked), the paper's method;
* ``B1``: a uniformly random grasp of G_robot (no geometric ranking);
* ``B2``: G_robot ranked: the same choice as A3 (the paper's two tables share that row);
* ``LAN``: in the style of the paper's LAN-grasp baseline, one coarse 2D box (the image box
  of the robot's region) and a uniformly random grasp whose grasp point the camera sees inside
  it;
* ``A3+side`` (beyond the paper): A3's ranking with the grasps that approach from the
  person's side (the metric's own side test, on the grounded PC_human) moved behind
  (`perception.approach_side`). With the oracle grounder that test nearly is the metric, so
  the other grounders' figures are the fair ones;
* ``tree``: what the tree's Select grasp ranks first with the default configuration
  (`perception.grasp_choice.handover_ranking`: a quality floor, A3, the tree's preferences).

Each chosen grasp is scored with the paper's metric (`perception.handover_metric`: N = 100
points, success when p > 0.8 and the grasp is not in the person's region) against the part a
person holds as the simulation labels it, never against the grounder's prediction: its
visible object points of the human-labelled parts (as the paper's single-view PC_human,
but labelled by the simulation). A second figure scores the same grasps against the part's
whole surface, rendered from ten viewpoints around the object
(`executive.sim.snapshot.true_region_points`): stricter, since the far side of a handle
counts too. A trial whose perception, grounding or
proposal fails counts as a failure of every method (its reason is kept).

With ``physical`` > 0 the first ``physical`` trials of each category and instance are also
carried out as whole handover sessions in pybullet with A3 (the tree, the simulated person):
success is the session's success with the person holding the object at the end. Those
sessions observe from the tree's own observation pose, not from the trial's viewpoint.

One module over 500 lines: one benchmark, the scene draw, the trial, the physical
sessions and the tables of the paper's Tables I and II, which share the trial's record; the
CLI and the summaries live in `executive/bench/cli.py`.
"""

from __future__ import annotations

import asyncio
import os
import time
import zlib
from collections import Counter, defaultdict
from collections.abc import Callable, Sequence
from dataclasses import asdict, dataclass, field, fields
from functools import partial
from pathlib import Path
from typing import Any, Literal

import numpy as np

from executive import runner
from executive.runner.core import Backend, EpisodeRow
from executive.runner.results import ResultsFileError, ResultsLog, ResultsWriter, episode_record
from perception.redaction import redact_url
from perception.types import FloatArray, Grasp

Method = Literal["A1", "A2", "A3", "B1", "B2", "LAN", "A3+side", "tree"]
METHODS: tuple[str, ...] = ("A1", "A2", "A3", "B1", "B2", "LAN", "A3+side", "tree")
GROUNDERS: tuple[str, ...] = ("oracle", "geometric", "vlm")
RECEIVERS: tuple[str, ...] = ("fixed", "random")
# The paper's Tables I and II (15 categories x 2 instances x 10 trials); LAN-grasp appears only
# in its user study, with no success rate.
PAPER: dict[str, float | None] = {"A1": 0.327, "A2": 0.810, "A3": 0.843, "B1": 0.623,
                                  "B2": 0.843, "LAN": None, "A3+side": None, "tree": None}
DESCRIPTION: dict[str, str] = {
    "A1": "no regions", "A2": "person's region only", "A3": "both regions (the method)",
    "B1": "random grasp in the robot's region", "B2": "ranked grasp in the robot's region",
    "LAN": "LAN-grasp style: random grasp in one coarse box",
    "A3+side": "A3, then approach from the far side of the person's region",
    "tree": "what the tree's Select grasp ranks first",
}


class AblationError(ValueError):
    """The ablation was asked for something it cannot run (unknown category, bad count)."""


@dataclass(frozen=True)
class AblationOptions:
    """What to run.

    Attributes
    ----------
    trials : trials per category and instance (paper: 10)
    instances : instances per category (paper: 2); capped at what each category has
    grounder : "oracle" (the simulation's labels, in grid cells), "geometric" or "vlm"
    grasps : candidate back end, "sampler" or "cgn"
    objects_dir : an external object set, or None for the built-in library
    categories : a subset of categories, or None for all
    physical : trials per category and instance also carried out in pybullet with A3
    workers : parallel processes
    seed : base seed; trial seeds derive from it, the category, instance and trial
    grid : visual prompt cells per side
    vlm : `executive.config.VLMConfig` as a dict, for grounder "vlm"
    tree : switches of `executive.config.TreeConfig` turned on, for the tree's own proposal
        and ranking (the ``tree`` row and the physical sessions), e.g. ``("lean_grasps",)``
    min_quality : the tree's sampler quality floor there (`TreeConfig.min_grasp_quality`);
        None: the configuration's own
    receivers : "fixed" (the simulated person as configured) or "random" (a receiver drawn
        per physical session from its seed: `executive.sim.receivers`)
    """

    trials: int = 10
    instances: int = 2
    grounder: str = "oracle"
    grasps: str = "sampler"
    objects_dir: Path | None = None
    categories: tuple[str, ...] | None = None
    physical: int = 1
    workers: int = 1
    seed: int = 0
    grid: int = 5
    vlm: dict[str, Any] = field(default_factory=dict)
    tree: tuple[str, ...] = ()
    receivers: str = "fixed"
    min_quality: float | None = None

    def __post_init__(self) -> None:
        from executive.config import tree_switch_names, unknown_switches

        unknown = unknown_switches(self.tree)
        if unknown:
            raise AblationError(f"unknown tree switch(es) {', '.join(unknown)}; known: "
                                f"{', '.join(tree_switch_names())}")
        for name in ("trials", "instances", "workers"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, int) or value < 1:
                raise AblationError(f"{name} must be a positive integer, got {value!r}")
        if isinstance(self.physical, bool) or not isinstance(self.physical, int) \
                or not 0 <= self.physical <= self.trials:
            raise AblationError(f"physical must be an integer in 0..trials ({self.trials}), got "
                                f"{self.physical!r}")
        if self.grounder not in GROUNDERS:
            raise AblationError(f"unknown grounder {self.grounder!r}; known: {GROUNDERS}")
        if self.grasps not in ("sampler", "cgn"):
            raise AblationError(f"unknown grasp back end {self.grasps!r}; known: sampler, cgn")
        if self.grounder == "vlm" and not self.vlm.get("base_url"):
            raise AblationError("grounder 'vlm' needs a VLM base URL")
        if self.min_quality is not None and not 0.0 <= self.min_quality <= 1.0:
            raise AblationError(f"min_quality must lie in [0, 1], got {self.min_quality!r}")
        if self.receivers not in RECEIVERS:
            raise AblationError(f"unknown receivers {self.receivers!r}; known: "
                                f"{', '.join(RECEIVERS)}")

    def tree_config(self) -> Any:
        """The `executive.config.TreeConfig` the tree runs with: the default, with ``tree``'s
        switches on, and those named ``no-<switch>`` off."""
        from executive.config import tree_config_of

        return tree_config_of(self.tree, self.min_quality)


@dataclass(frozen=True)
class TrialSpec:
    """One trial: the scene and what to run on it (sent to a worker process)."""

    category: str
    instance: int
    trial: int
    seed: int
    options: AblationOptions


@dataclass
class TrialResult:
    """The outcome of every method on one trial.

    ``success[m]`` is the paper's metric for method m's grasp against the person's part as
    the wrist camera sees it; ``success_surface[m]`` the same against its whole surface;
    ``p[m]`` the first's p (None when m had no grasp to choose); ``error`` why the trial
    failed before any choice.
    """

    category: str
    instance: int
    trial: int
    seed: int
    success: dict[str, bool] = field(default_factory=dict)
    success_surface: dict[str, bool] = field(default_factory=dict)
    p: dict[str, float | None] = field(default_factory=dict)
    n_candidates: int = 0
    any_passes: bool = False  # some candidate passes the metric: what a perfect choice gets
    backend: str = ""
    grounder: str = ""
    viewpoint: dict[str, float] = field(default_factory=dict)
    error: str | None = None
    wall_s: float = 0.0


@dataclass
class PhysicalResult:
    category: str
    instance: int
    trial: int
    seed: int
    success: bool
    outcome: str
    reason: str
    dropped: bool
    sim_s: float
    wall_s: float
    digest: str = ""  # `SessionResult.digest`: the same as `run` with this seed gives
    # the five criteria (`executive.bench.criteria.HandoverCriteria` as a dict); None for a
    # session that did not run, or one from before they were judged
    criteria: dict[str, Any] | None = None
    # the drawn receiver (`executive.sim.receivers.ReceiverDraw` as a dict) with receivers
    # "random"; None with the configured person
    receiver: dict[str, Any] | None = None


def trial_seed(base: int, category: str, instance: int, trial: int) -> int:
    """A seed for one trial that does not depend on which other trials run."""
    key = zlib.crc32(f"{category}/{instance}/{trial}".encode())
    return int((base * 1_000_003 + key) % (2**31 - 1))


# --- the camera viewpoint ----------------------------------------------------------------------

VIEW_TARGET = np.array([0.52, 0.0, 0.0])  # m, world: the middle of where objects are placed


def viewpoint(seed: int) -> tuple[FloatArray, dict[str, float]]:
    """The arm configuration (rad) that puts the wrist camera at the trial's seeded viewpoint.

    The camera looks at a point within 2 cm of the middle of the object area from 0.42-0.56 m
    away, 62-85 degrees above the table, from the robot's side turned up to 30 degrees about
    the vertical, the image rolled up to 25 degrees. An unreachable draw is drawn again (up to
    8 times); then the tree's observation pose is used.

    Returns
    -------
    (q, description) : (7,) rad, and the drawn distance (m) and angles (rad).
    """
    from executive.sim.snapshot import look_at
    from motion.ik import solve_ik
    from motion.robot import RobotModel

    robot = RobotModel()
    rng = np.random.default_rng([seed, 0x5EE])
    for _ in range(8):
        distance = rng.uniform(0.42, 0.56)
        elevation = np.radians(rng.uniform(62.0, 85.0))
        azimuth = np.radians(rng.uniform(-30.0, 30.0))
        roll = np.radians(rng.uniform(-25.0, 25.0))
        target = VIEW_TARGET + np.array([*rng.uniform(-0.02, 0.02, 2), 0.0])
        # the eye on the robot's side of the target (towards -x), turned by the azimuth
        back = np.array([-np.cos(azimuth) * np.cos(elevation),
                         -np.sin(azimuth) * np.cos(elevation), np.sin(elevation)])
        eye = target + distance * back
        # image x along -y for a camera facing +x, then rolled
        T = look_at(eye, target, np.array([1.0, 0.0, 0.0]), roll)
        result = solve_ik(robot, T, robot.observe, frame="camera_color_frame")
        if result.success:
            return result.q, {"distance_m": float(distance),
                              "elevation_rad": float(elevation),
                              "azimuth_rad": float(azimuth), "roll_rad": float(roll)}
    return robot.observe.copy(), {"fallback": 1.0}


# --- the methods -------------------------------------------------------------------------------

def lan_box_choice(grasps: Sequence[Grasp], mask_robot: np.ndarray, T_world_camera: FloatArray,
                   K: FloatArray, rng: np.random.Generator) -> Grasp | None:
    """A uniformly random grasp whose grasp point projects inside the bounding box of the
    robot region's pixels (one coarse 2D box, as LAN-grasp grounds), or None if none does."""
    rows, cols = np.nonzero(mask_robot)
    if len(rows) == 0 or not grasps:
        return None
    c0, c1, r0, r1 = cols.min(), cols.max(), rows.min(), rows.max()
    points = np.array([g.T_world_grasp[:3, 3] for g in grasps])
    T_camera_world = np.linalg.inv(T_world_camera)
    cam = points @ T_camera_world[:3, :3].T + T_camera_world[:3, 3]
    ahead = cam[:, 2] > 1e-6
    u = K[0, 0] * cam[:, 0] / np.where(ahead, cam[:, 2], 1.0) + K[0, 2]
    v = K[1, 1] * cam[:, 1] / np.where(ahead, cam[:, 2], 1.0) + K[1, 2]
    inside = np.flatnonzero(ahead & (u >= c0) & (u <= c1 + 1) & (v >= r0) & (v <= r1 + 1))
    if len(inside) == 0:
        return None
    return grasps[int(rng.choice(inside))]


def choose(method: str, grasps: Sequence[Grasp], regions: Any, frame: Any,
           seed: int, tree: Any = None) -> Grasp | None:
    """Method ``method``'s grasp among ``grasps`` (None when it has none to choose); the
    ``tree`` row ranks with ``tree`` (an `executive.config.TreeConfig`; None: the default)."""
    from perception.exceptions import PerceptionError
    from perception.grasp_selection import rank_grasps

    rng = np.random.default_rng([seed, METHODS.index(method)])
    if method == "LAN":
        return lan_box_choice(grasps, regions.mask_robot, frame.T_world_camera,
                              frame.intrinsics.K, rng)
    if method in ("A3+side", "tree"):
        from executive.config import SessionConfig, TreeConfig
        from perception.grasp_choice import HandoverChoiceOptions, handover_ranking

        options = HandoverChoiceOptions(mode="A3", min_quality=0.0, approach_side=True,
                                        releasable=False) if method == "A3+side" else \
            SessionConfig(selection="A3", tree=tree or TreeConfig()).choice_options()
        try:
            ranking, _ = handover_ranking(grasps, regions, seed, options)
        except PerceptionError:
            return None
        return ranking.grasps[0] if ranking.grasps else None
    mode = "A3" if method == "B2" else method
    try:
        ranking = rank_grasps(list(grasps), regions.pc_human, regions.pc_robot,
                              mode=mode,  # type: ignore[arg-type]
                              rng=rng)
    except PerceptionError:
        return None
    return ranking.grasps[0] if ranking.grasps else None


def _vlm_cells(prompt: Any, observation: Any, category: str, vlm: dict[str, Any],
               seed: int) -> tuple[Any, str]:
    """Ask the VLM as the tree does (attempts, each time-bounded); the geometric grounder
    answers when every attempt fails. Returns the cells and the grounder that answered."""
    import random

    from executive.config import VLMConfig
    from perception.geometric_grounding import GeometricGrounder
    from perception.grounding import region_masks
    from perception.vlm_client import VLMClient
    from perception.vlm_grounding import ask_regions

    cfg = VLMConfig(**vlm)
    options = cfg.client_options()

    async def ask() -> Any:
        client = VLMClient(options, rng=random.Random(seed))  # a connection per call
        for _ in range(cfg.attempts):
            try:
                cells, _ = await ask_regions(client, prompt.image, category, prompt.n,
                                             deadline=time.monotonic() + cfg.timeout)
                region_masks(prompt, observation, cells)  # enough points on both sides
                return cells
            except Exception:  # noqa: BLE001 - any failed attempt asks again, as the tree
                continue
        return None

    cells = asyncio.run(ask())
    if cells is not None:
        return cells, "vlm"
    return GeometricGrounder().ground(prompt, observation), "geometric"


def run_trial(spec: TrialSpec) -> TrialResult:
    """Build the trial's scene, observe, ground, propose once and score every method."""
    from executive.config import SimConfig
    from executive.sim.snapshot import observe_scene_with_truth
    from perception.grasp_proposals import lean_point, propose_grasps
    from perception.grounding import OracleGrounder, region_masks
    from perception.handover_metric import handover_grasp_success
    from perception.types import LABEL_HUMAN
    from perception.visual_prompt import draw_visual_prompt

    opts = spec.options
    t0 = time.perf_counter()
    out = TrialResult(spec.category, spec.instance, spec.trial, spec.seed)
    try:
        q_view, out.viewpoint = viewpoint(spec.seed)
        obs, surface_human = observe_scene_with_truth(
            spec.category, spec.instance, spec.seed, SimConfig(objects_dir=opts.objects_dir),
            q_view)
        frame = obs.frame
        labels = frame.part_labels
        assert labels is not None
        visible_human = obs.cloud_world[
            labels[obs.pixels[:, 0], obs.pixels[:, 1]] == LABEL_HUMAN]
        if len(visible_human) == 0:
            raise RuntimeError("the part a person holds is not visible from this viewpoint")
        prompt = draw_visual_prompt(frame.rgb, obs.bbox, opts.grid)
        if opts.grounder == "oracle":
            # every cell: a perfect grounder is not limited to a VLM's few cells
            cells = OracleGrounder(k=prompt.n_cells).ground(prompt, obs)
            out.grounder = "oracle"
        elif opts.grounder == "geometric":
            from perception.geometric_grounding import GeometricGrounder

            cells, out.grounder = GeometricGrounder().ground(prompt, obs), "geometric"
        else:
            cells, out.grounder = _vlm_cells(prompt, obs, spec.category, opts.vlm, spec.seed)
        regions = region_masks(prompt, obs, cells)
        # as the tree proposes (with its switches): one candidate set for every method
        tree = opts.tree_config()
        lean = lean_point(regions.pc_human) if tree.lean_grasps else None
        proposal = propose_grasps(obs, opts.grasps, spec.seed, lean, tree.thin_part_grasps,
                                  tree.cover_parts)
        out.backend, out.n_candidates = proposal.backend, len(proposal.grasps)
        if not proposal.grasps:
            raise RuntimeError(f"{proposal.backend} proposed no grasp")
        out.any_passes = any(
            handover_grasp_success(g, visible_human, rng=spec.seed).success
            for g in proposal.grasps)
        for method in METHODS:
            grasp = choose(method, proposal.grasps, regions, frame, spec.seed, tree)
            if grasp is None:
                out.success[method], out.p[method] = False, None
                out.success_surface[method] = False
                continue
            score = handover_grasp_success(grasp, visible_human, rng=spec.seed)
            out.success[method], out.p[method] = bool(score.success), float(score.p)
            out.success_surface[method] = bool(
                handover_grasp_success(grasp, surface_human, rng=spec.seed).success)
    except Exception as exc:  # noqa: BLE001 - a failed trial counts against every method
        out.error = f"{type(exc).__name__}: {exc}"
        out.success = dict.fromkeys(METHODS, False)
        out.success_surface = dict.fromkeys(METHODS, False)
        out.p = dict.fromkeys(METHODS)
    out.wall_s = time.perf_counter() - t0
    return out


def run_physical(spec: TrialSpec, record: Path | None = None) -> PhysicalResult:
    """Carry out the trial's scene as a whole A3 handover session in pybullet; with
    ``record``, keep its session folder (`executive.sim.session.run_simulated`) there."""
    from executive.config import SessionConfig, SimConfig, VLMConfig
    from executive.sim.platform import TABLE_TOP
    from executive.sim.session import run_simulated

    opts = spec.options
    grounder = opts.grounder
    sim = SimConfig(objects_dir=opts.objects_dir)
    receiver = None
    if opts.receivers == "random":
        from executive.sim.receivers import draw_receiver, receiver_config

        receiver = draw_receiver(spec.seed)
        sim = sim.model_copy(update={"person": receiver_config(sim.person, receiver)})
    cfg = SessionConfig(object=spec.category, instance=spec.instance, seed=spec.seed,
                        grounder=grounder,  # type: ignore[arg-type]
                        grasps=opts.grasps,  # type: ignore[arg-type]
                        selection="A3", vlm=VLMConfig(**opts.vlm), sim=sim,
                        tree=opts.tree_config())
    t0 = time.perf_counter()
    result = run_simulated(cfg, record=record)
    facts = result.facts
    held = bool(result.person_holds_object)
    position = facts.object_position or (0.0, 0.0, 0.0)
    on_table = True if facts.object_on_table is None else facts.object_on_table
    dropped = (not held and not facts.object_in_gripper
               and (not on_table or position[2] < TABLE_TOP - 0.01))
    criteria = _criteria(spec, result)
    return PhysicalResult(spec.category, spec.instance, spec.trial, spec.seed,
                          success=result.outcome == "success" and held, outcome=result.outcome,
                          reason=result.reason, dropped=bool(dropped), sim_s=result.sim_time,
                          wall_s=time.perf_counter() - t0, digest=result.digest,
                          criteria=asdict(criteria),
                          receiver=None if receiver is None else receiver.to_json())


def _criteria(spec: TrialSpec, result: Any) -> Any:
    """The session's five criteria; the executed grasp is scored on the part's true surface
    in the trial's scene as it settled (the same seed builds the same scene)."""
    from executive.bench.criteria import executed_affordance, judge
    from executive.config import SimConfig
    from executive.sim.platform import PyBulletPlatform
    from executive.sim.snapshot import true_region_points
    from motion.robot import RobotModel
    from perception.pointcloud import transform_points

    carried = result.facts.T_object_tool_carried
    affordance = None
    if carried is not None:
        with PyBulletPlatform(SimConfig(objects_dir=spec.options.objects_dir), spec.category,
                              spec.instance, spec.seed, q_start=RobotModel().observe) as world:
            human, _ = true_region_points(world)
            T_world_object = world.object_pose()
        T_object_world = np.asarray(np.linalg.inv(T_world_object), dtype=np.float64)
        human_object = transform_points(T_object_world, human)
        affordance = executed_affordance(np.asarray(carried, float), human_object, spec.seed)
    return judge(result, affordance)


# --- the campaign -------------------------------------------------------------------------------

def plan(options: AblationOptions) -> list[TrialSpec]:
    """Every trial of ``options``, in category, instance, trial order.

    Raises
    ------
    AblationError
        For a category neither the library nor the object set has.
    """
    if options.objects_dir is not None:
        from executive.sim.object_sets import load_object_set

        objects = load_object_set(options.objects_dir)
        known = objects.categories
        count: Callable[[str], int] = lambda c: len(objects.instances(c))  # noqa: E731
    else:
        from executive.sim.object_library import CATEGORIES, instances_of

        known, count = CATEGORIES, instances_of
    from executive.sim.object_sets import normalise_category

    categories = [normalise_category(c) for c in (options.categories or known)]
    unknown = [c for c in categories if c not in known]
    if unknown:
        raise AblationError(f"unknown categories {unknown}; known: {', '.join(known)}")
    return [TrialSpec(c, i, t, trial_seed(options.seed, c, i, t), options)
            for c in categories for i in range(min(options.instances, count(c)))
            for t in range(options.trials)]


def _init_worker(threads: int) -> None:
    os.environ.setdefault("OMP_NUM_THREADS", str(threads))
    try:
        import torch

        torch.set_num_threads(threads)
    except ImportError:
        pass


JobKind = Literal["trial", "physical"]


@dataclass(frozen=True)
class BenchJob:
    """One episode of the ablation for the campaign runner: a trial, or its physical session.

    Attributes
    ----------
    kind : "trial" (perception, grounding and every method's choice) or "physical" (the whole
        A3 session in pybullet)
    spec : the trial
    threads : CPU threads the episode's process may use (torch, OpenMP)
    """

    kind: JobKind
    spec: TrialSpec
    threads: int = 1

    @property
    def seed(self) -> int:
        """The trial's seed."""
        return self.spec.seed


def plan_jobs(options: AblationOptions, threads: int = 1) -> list[BenchJob]:
    """Every trial of `plan`, then the physical sessions of the first ``options.physical``
    trials of each category and instance."""
    specs = plan(options)
    return ([BenchJob("trial", s, threads) for s in specs]
            + [BenchJob("physical", s, threads) for s in specs if s.trial < options.physical])


def job_key(job: BenchJob) -> str:
    """The episode's identity in a results file: kind, category, instance, trial and seed."""
    s = job.spec
    return f"{job.kind}/{s.category}/{s.instance}/{s.trial}/seed={s.seed}"


def run_job(job: BenchJob, record_dir: str | None = None) -> TrialResult | PhysicalResult:
    """Run one episode of the ablation (in a worker process); with ``record_dir``, a physical
    session keeps its session folder there."""
    _init_worker(job.threads)
    if job.kind == "trial":
        return run_trial(job.spec)
    s = job.spec
    record = Path(record_dir) / f"{s.category}-{s.instance}-trial{s.trial}-seed{s.seed}" \
        if record_dir else None
    return run_physical(job.spec, record)


def job_result(row: EpisodeRow[BenchJob]) -> TrialResult | PhysicalResult:
    """The episode's result from the runner's row. A trial whose process failed counts
    against every method (as one whose perception failed); a failed session is a "crash"."""
    if row.failure is None:
        result: TrialResult | PhysicalResult = row.value
        return result
    s, reason = row.spec.spec, row.failure.reason
    if row.spec.kind == "trial":
        return TrialResult(s.category, s.instance, s.trial, s.seed,
                           success=dict.fromkeys(METHODS, False),
                           success_surface=dict.fromkeys(METHODS, False),
                           p=dict.fromkeys(METHODS), error=reason, wall_s=row.wall_s)
    return PhysicalResult(s.category, s.instance, s.trial, s.seed, success=False,
                          outcome="crash", reason=reason, dropped=False, sim_s=0.0,
                          wall_s=row.wall_s)


def job_record(row: EpisodeRow[BenchJob], result: TrialResult | PhysicalResult
               ) -> dict[str, Any]:
    """The episode's line in a results file."""
    s = row.spec.spec
    spec = {"kind": row.spec.kind, "category": s.category, "instance": s.instance,
            "trial": s.trial, "seed": s.seed}
    return episode_record(row, job_key(row.spec), spec, asdict(result))


def _from_dict(cls: type[Any], data: dict[str, Any]) -> Any:
    names = {f.name for f in fields(cls)}
    return cls(**{k: v for k, v in data.items() if k in names})


def _record_result(log: ResultsLog, record: dict[str, Any]) -> TrialResult | PhysicalResult:
    result, kind = record.get("result"), (record.get("spec") or {}).get("kind")
    if not isinstance(result, dict) or kind not in ("trial", "physical"):
        raise ResultsFileError(f"{log.path}: episode {record['key']} holds no trial or session "
                               "result")
    return _from_dict(TrialResult if kind == "trial" else PhysicalResult, result)


def results_from_log(log: ResultsLog, order: Sequence[BenchJob] = ()
                     ) -> tuple[list[TrialResult], list[PhysicalResult]]:
    """The trials and physical sessions a results file holds, in campaign order (``order``'s
    first).

    Raises
    ------
    ResultsFileError
        When an episode line holds no result or is of an unknown kind.
    """
    results = [_record_result(log, r) for r in log.ordered(job_key(j) for j in order)]
    return ([r for r in results if isinstance(r, TrialResult)],
            [r for r in results if isinstance(r, PhysicalResult)])


# What a trial's result depends on besides its key (category, instance, trial and seed): a
# resumed campaign must have been run with the same
_IDENTITY = ("grounder", "grasps", "objects_dir", "grid", "vlm", "receivers", "min_quality")
# what a header from before an option existed ran with
_IDENTITY_BEFORE = {"receivers": "fixed", "min_quality": None}
def _switches_of(config: dict[str, Any]) -> dict[str, bool]:
    """The tree switches a results file's header says it ran with: as recorded, or (from
    before they were recorded) the old defaults and its ``tree`` list."""
    from executive.config import recorded_switches, switch_settings

    switches = recorded_switches(config)
    if "tree_switches" not in config:
        switches.update(switch_settings(config.get("tree") or []))
    return switches


def check_resumable(options: AblationOptions, config: dict[str, Any]) -> None:
    """Refuse to resume a results file written with other options than ``options``.

    Raises
    ------
    AblationError
        Naming the first option that differs.
    """
    mine = config_json(options)
    for name in _IDENTITY:
        theirs = config.get(name, _IDENTITY_BEFORE.get(name))
        if mine.get(name) != theirs:
            raise AblationError(f"the results were run with {name} {theirs!r}, not "
                                f"{mine.get(name)!r}")
    from executive.config import switches_differing

    differ = switches_differing(_switches_of(mine), _switches_of(config))
    if differ:
        raise AblationError(f"the results were run with other tree switches: {differ}")


def options_from_config(config: dict[str, Any]) -> AblationOptions:
    """The options a results file's header describes (`config_json`'s dict).

    Raises
    ------
    AblationError
        When the header does not describe valid options.
    """
    names = {f.name for f in fields(AblationOptions)}
    data = {k: v for k, v in config.items() if k in names}
    if data.get("objects_dir"):
        data["objects_dir"] = Path(data["objects_dir"])
    if data.get("categories") is not None:
        data["categories"] = tuple(data["categories"])
    if data.get("tree") is not None:
        data["tree"] = tuple(data["tree"])
    try:
        return AblationOptions(**data)
    except TypeError as exc:
        raise AblationError(f"not an ablation's configuration: {exc}") from None


def run_ablation(options: AblationOptions,
                 on_done: Callable[[str, Any], None] | None = None, *,
                 backend: Backend | None = None, results: ResultsWriter | None = None,
                 resumed: ResultsLog | None = None, record_dir: str | None = None,
                 episode_timeout: float = 3600.0) -> dict[str, Any]:
    """Run every trial (and the physical sessions) and summarise them (`summarise`).

    Parameters
    ----------
    options
        What to run.
    on_done
        ``on_done(kind, result)`` as each trial ("trial") or session ("physical") ends.
    backend
        Where the episodes run; None: `executive.runner.LocalBackend` with ``options.workers``
        processes (each episode in its own).
    results
        Where each episode's line is written as it ends.
    resumed
        A results file of an earlier run of the same campaign: its episodes are not run again
        and count in the summary.
    record_dir
        A folder for the physical sessions' session folders.
    episode_timeout
        Wall-clock limit per episode with the default back end, s.

    Returns
    -------
    dict
        `summarise`'s document over every episode (the resumed ones too).
    """
    threads = 1
    if backend is None:
        backend = runner.LocalBackend(options.workers, episode_timeout)
    if isinstance(backend, runner.LocalBackend):
        threads = max(1, (os.cpu_count() or 1) // backend.workers)
    jobs = plan_jobs(options, threads)
    done_keys = resumed.keys() if resumed is not None else set()
    skip = {i for i, job in enumerate(jobs) if job_key(job) in done_keys}
    fn = partial(run_job, record_dir=record_dir) if record_dir else run_job
    t0 = time.perf_counter()
    collected: dict[str, TrialResult | PhysicalResult] = {}
    if resumed is not None:
        collected = {r["key"]: _record_result(resumed, r) for r in resumed.records}
    for row in runner.run_episodes(jobs, fn, backend, skip):
        result = job_result(row)
        if results is not None:
            results.write(job_record(row, result))
        collected[job_key(row.spec)] = result
        if on_done is not None:
            on_done(row.spec.kind, result)
    wall = time.perf_counter() - t0 + (resumed.elapsed_s() if resumed is not None else 0.0)
    # plan order, then what the resumed file holds beyond this plan
    keys = list(dict.fromkeys([job_key(j) for j in jobs] + list(collected)))
    ordered = [collected[k] for k in keys if k in collected]
    trials = [r for r in ordered if isinstance(r, TrialResult)]
    physical = [r for r in ordered if isinstance(r, PhysicalResult)]
    return summarise(options, trials, physical, wall)


def _rate(k: int, n: int) -> float:
    return k / n if n else 0.0


def config_json(options: AblationOptions) -> dict[str, Any]:
    """The options as plain JSON, the VLM's URL redacted and its key left out."""
    config = asdict(options)
    config["objects_dir"] = str(options.objects_dir) if options.objects_dir else None
    config["categories"] = list(options.categories) if options.categories else None
    config["tree"] = list(options.tree)
    # every switch as it ran, whatever the defaults were then
    from executive.config import tree_switches

    config["tree_switches"] = tree_switches(options.tree_config())
    config["vlm"] = {k: redact_url(v) if k == "base_url" and isinstance(v, str) else v
                     for k, v in options.vlm.items() if k != "api_key"}
    return config


def summarise(options: AblationOptions, trials: Sequence[TrialResult],
              physical: Sequence[PhysicalResult], wall_s: float = 0.0) -> dict[str, Any]:
    """The JSON document: config, one row per method, the physical result and every trial."""
    categories = list(dict.fromkeys(t.category for t in trials))
    rows = []
    for method in METHODS:
        per_category = {}
        for cat in categories:
            mine = [t for t in trials if t.category == cat]
            k = sum(t.success.get(method, False) for t in mine)
            per_category[cat] = {"success_rate": _rate(k, len(mine)), "successes": k,
                                 "n": len(mine)}
        k = sum(t.success.get(method, False) for t in trials)
        k_surface = sum(t.success_surface.get(method, False) for t in trials)
        rows.append({"method": method, "description": DESCRIPTION[method],
                     "success_rate": _rate(k, len(trials)), "successes": k, "n": len(trials),
                     "success_rate_surface": _rate(k_surface, len(trials)),
                     "paper": PAPER[method], "per_category": per_category})
    phys: dict[str, Any] = {"success_rate": _rate(sum(r.success for r in physical),
                                                  len(physical)),
                            "successes": sum(r.success for r in physical), "n": len(physical),
                            "dropped": sum(r.dropped for r in physical),
                            "outcomes": dict(Counter(r.outcome for r in physical)),
                            "per_category": {}, "episodes": [asdict(r) for r in physical]}
    from executive.bench.criteria import HandoverCriteria, summarise_criteria

    phys["criteria"] = summarise_criteria(
        [(r.category, HandoverCriteria(**r.criteria) if r.criteria else None)
         for r in physical])
    by_cat: dict[str, list[PhysicalResult]] = defaultdict(list)
    for r in physical:
        by_cat[r.category].append(r)
    for cat, rs in by_cat.items():
        k = sum(r.success for r in rs)
        phys["per_category"][cat] = {"success_rate": _rate(k, len(rs)), "successes": k,
                                     "n": len(rs)}
    config = config_json(options)
    backends = Counter(t.backend for t in trials if t.backend)
    grounders = Counter(t.grounder for t in trials if t.grounder)
    return {
        "config": config,
        "rows": rows,
        "physical": phys,
        "failed_trials": sum(t.error is not None for t in trials),
        "best_choice_rate": _rate(sum(t.any_passes for t in trials), len(trials)),
        "backends": dict(backends),
        "grounders": dict(grounders),
        "median_candidates": float(np.median([t.n_candidates for t in trials]))
        if trials else 0.0,
        "wall_s": wall_s,
        "trials": [asdict(t) for t in trials],
    }


def paper_order_holds(report: dict[str, Any]) -> dict[str, bool]:
    """The orderings the paper reports: A1 < A2 <= A3 and B1 < B2."""
    rate = {row["method"]: row["success_rate"] for row in report["rows"]}
    return {"A1 < A2": rate["A1"] < rate["A2"], "A2 <= A3": rate["A2"] <= rate["A3"],
            "B1 < B2": rate["B1"] < rate["B2"]}
