"""Session configuration (pydantic models with SI units), with offline defaults."""

from __future__ import annotations

import os
import re
from collections.abc import Iterable
from dataclasses import replace
from pathlib import Path
from typing import TYPE_CHECKING, Any, Literal
from urllib.parse import urlsplit

from pydantic import BaseModel, ConfigDict, Field, field_validator, model_validator

if TYPE_CHECKING:
    from perception.grasp_choice import HandoverChoiceOptions
    from perception.grasp_load import LoadOptions
    from perception.vlm_client import VLMOptions

# early_pull: reaches for the object while it is still moving and pulls at once
PersonBehaviour = Literal["cooperative", "never_pull", "walk_away", "moves_hand", "absent",
                          "early_pull", "pushes", "lifts"]
# oracle: simulation ground truth; vlm: the paper's VLM, falling back to geometric;
# geometric: shape only, offline; auto: vlm when a VLM is configured, else geometric.
GrounderName = Literal["oracle", "vlm", "geometric", "auto"]
# sampler: the antipodal sampler (fast, no learned weights); cgn: Contact-GraspNet, falling
# back to the sampler when it proposes nothing usable.
GraspBackend = Literal["sampler", "cgn"]
# The paper's comparisons: A1 no regions, A2 the person's region only, A3 (= B2) the full
# method, B1 a random robot-region grasp.
SelectionMode = Literal["A1", "A2", "A3", "B1"]


class _Model(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True)


class PersonConfig(_Model):
    """The simulated receiving person."""

    behaviour: PersonBehaviour = "cooperative"
    pull_force: float = Field(12.0, ge=0.0, le=80.0, description="N, along the pull direction")
    reach_speed: float = Field(0.35, gt=0.0, le=2.0, description="hand speed when reaching, m/s")
    grip_limit: float = Field(60.0, gt=0.0, description="hand lets go above this force, N")
    passive_grip: float = Field(10.0, gt=0.0, description="... while not pulling, N")
    passive_hold: float = Field(1.0, gt=0.0, description="a never_pull hand's holding force, N")
    push_force: float = Field(12.0, ge=0.0, le=80.0,
                              description="pushes / lifts: the hand's push on the object, N")
    walk_away_after: float = Field(2.0, ge=0.0, description="s after the object is lifted")
    hand_shift: tuple[float, float, float] = Field(
        (0.0, -0.2, 0.0), description="moves_hand: where the waiting hand moves, m (world)")
    move_hand_after: float = Field(1.0, ge=0.0, description="moves_hand: s after the lift")
    standoff: float = Field(1.05, ge=0.7, le=1.6, description="torso centre x, m")
    lateral: float = Field(0.0, ge=-0.4, le=0.4, description="torso centre y, m")
    shoulder_height: float = Field(0.60, ge=0.2, le=0.9,
                                   description="above the table top, m (about 0.25-0.4 seated)")
    upper_arm: float = Field(0.30, ge=0.2, le=0.4, description="m")
    forearm: float = Field(0.26, ge=0.18, le=0.35, description="elbow to wrist, m")


class SimConfig(_Model):
    """The pybullet world."""

    time_step: float = Field(1.0 / 240.0, gt=0.0, le=0.01, description="s")
    solver_iterations: int = Field(50, ge=10, le=500)
    grip_force: float = Field(30.0, gt=0.0, le=235.0,
                              description="finger force when none is asked for (grip.enabled "
                                          "off), N")
    finger_control: Literal["position", "force"] = Field(
        "position", description="position: a force-limited position motor (the pads settle "
                                "at 10-30 N whatever the limit); force: close at a set speed, "
                                "then press with the asked pad force (docs/calibration.md)")
    wrench_noise: float = Field(0.3, ge=0.0, description="std of each force axis, N")
    wrench_bias: tuple[float, float, float] = (0.0, 0.0, 0.0)
    gui: bool = False
    person: PersonConfig = PersonConfig()
    objects_dir: Path | None = Field(
        None, description="an external object set (executive/sim/object_sets.py); None: the "
                          "built-in library")


class ReleaseConfig(_Model):
    """Release-on-pull detector."""

    threshold: float = Field(6.0, gt=0.0, description="pull above the still baseline, N")
    hold_time: float = Field(0.05, ge=0.0, description="pull must last this long, s")
    settle_time: float = Field(0.30, ge=0.0, description="stillness before the baseline, s")
    baseline_time: float = Field(0.15, gt=0.0, description="still baseline window (median), s")
    timeout: float = Field(15.0, gt=0.0, description="wait for a pull at most, s")
    hand_distance: float = Field(0.15, gt=0.0, description="person wrist within this, m")
    object_distance: float = Field(
        0.15, gt=0.0, description="or the wrist within this of the held object's nearest "
                                  "seen point, m")


CLEAR_MARGIN = 0.03
"""m beyond the region test's 0.02 m that `TreeConfig.keep_clear_first` keeps grasps from the
person's region: the geometric grounder's cells stop that far short of the robot's part."""


class TreeConfig(_Model):
    """Behaviour-tree settings."""

    rate: float = Field(30.0, gt=1.0, le=1000.0, description="ticks per simulated second, Hz")
    grid: int = Field(5, ge=2, le=10, description="visual prompt cells per side")
    grasp_attempts: int = Field(3, ge=1, le=20)
    perceive_attempts: int = Field(3, ge=1, le=20, description="detections tried per pick")
    pick_attempts: int = Field(2, ge=1, le=5,
                               description="picks from a fresh look (after a drop or a miss)")
    serve_attempts: int = Field(
        3, ge=1, le=10, description="handover poses tried per grasp: each one after the "
                                    "first follows a pose no collision-free carry reached "
                                    "(1: none)")
    fetch_attempts: int = Field(
        2, ge=1, le=5, description="fetches (pick, then carry) in all: each one after the "
                                   "first follows an object slipped out of the fingers in the "
                                   "carry, picked up again (1: none)")
    frame_timeout: float = Field(1.0, gt=0.0, description="camera frames missing at most, s")
    person_timeout: float = Field(10.0, gt=0.0, description="s")
    max_duration: float = Field(120.0, gt=0.0, description="episode bound, simulated s")
    speed_scale: float = Field(0.6, gt=0.0, le=1.0, description="of the joint velocity limits")
    min_grasp_quality: float = Field(0.4, ge=0.0, le=1.0, description="sampler quality floor")
    tracking_margin: float = Field(3.0, gt=0.0, description="s past a trajectory's end")
    releasable_first: bool = Field(
        True, description="rank last the grasps a person's pull would jam in the open fingers")
    approach_side_first: bool = Field(
        True, description="rank behind the grasps that approach from the person's side")
    holdable_first: bool = Field(
        False, description="with grip.enabled off, rank last the grasps whose estimated load "
                          "needs more pad force than the gripper closes with when none is "
                          "asked for (sim.grip_force), by grip.* (perception/grasp_load.py)")
    presentable_first: bool = Field(
        True, description="rank behind the grasps whose approach points back against the "
                          "direction from the robot's part to the person's (the handover "
                          "would present them facing the robot)")
    lean_grasps: bool = Field(
        True, description="the sampler also tries approaches leaning towards the middle of "
                          "the person's region (docs/benchmarks.md, \"Candidates on new "
                          "shapes\")")
    thin_part_grasps: bool = Field(
        True, description="the sampler also pinches thin parts lying on the table at their "
                          "edges")
    cover_parts: bool = Field(
        False, description="the sampler shares its candidate budget over the whole object "
                          "(20 mm cubes) instead of spending it on the best-scoring part, "
                          "so a thin blade beside a round handle keeps candidates")
    keep_clear_first: bool = Field(
        False, description="rank behind the grasps within 0.05 m of the person's region (the "
                           "region test's 0.02 m and the 0.03 m the grounded region may fall "
                           "short of the part), and when no grasp above min_grasp_quality "
                           "keeps that clear, rank the lower ones too")
    widen_ranking: bool = Field(
        True, description="after the robot region's grasps, rank every other grasp outside "
                          "the person's region (A3 only)")
    second_look: bool = Field(
        False, description="look again from further back at an object the view cuts at the "
                           "image border (off: it helped the library's large objects, not the "
                           "held-out thin ones; docs/benchmarks.md)")
    complete_cut_view: bool = Field(
        True, description="without second_look, still look again at an object the view cuts, "
                          "and add what that view shows to the model of its extent only (the "
                          "collision scene, the held object, the separation guard); regions "
                          "and grasps stay those of the first view")


class MotionConfig(_Model):
    """Collision margins, and speed and separation near the person (ISO 10218-1)."""

    collision_margin: float = Field(0.01, ge=0.0, le=0.2, description="arm to obstacles, m")
    held_margin: float = Field(0.02, ge=0.0, le=0.2, description="held object to obstacles, m")
    reduced_speed: float = Field(0.25, gt=0.0, le=2.0, description="tool near the person, m/s")
    zone_radius: float = Field(0.5, ge=0.0, le=3.0, description="reduced speed within, m")
    min_separation: float = Field(0.05, ge=0.0, le=1.0,
                                  description="to the person but the receiving hand, m")
    retarget_threshold: float = Field(0.02, gt=0.0, le=0.5,
                                      description="hand motion that moves the goal, m")
    max_protective_stop: float = Field(
        20.0, gt=0.0, description="a protective stop this long ends the session, s")


class VLMConfig(_Model):
    """The vision-language model asked for the regions (OpenAI-compatible chat completions).

    The API key is never part of the configuration: it is read from the environment variable
    named by ``api_key_env`` when the client is made.
    """

    # a base URL may carry credentials: errors never quote the input
    model_config = ConfigDict(extra="forbid", frozen=True, hide_input_in_errors=True)

    base_url: str | None = Field(None, description="e.g. https://api.openai.com/v1; None: off")
    model: str = Field("gpt-4o", min_length=1)
    api_key_env: str = Field("HANDOVER_VLM_API_KEY", min_length=1, pattern=r"^[A-Za-z_]\w*$")
    attempts: int = Field(3, ge=1, le=10, description="questions asked before falling back")
    timeout: float = Field(20.0, gt=0.0, le=300.0, description="per question, wall s")
    http_retries: int = Field(2, ge=0, le=10, description="per question, on 429/5xx/drops")
    backoff_base: float = Field(0.5, ge=0.0, description="s")
    backoff_max: float = Field(8.0, ge=0.0, description="s")
    jitter: float = Field(0.5, ge=0.0, le=1.0, description="fraction of each backoff")
    retry_after_max: float = Field(30.0, ge=0.0, description="longest Retry-After honoured, s")
    max_tokens: int = Field(300, ge=16, le=4096)

    @field_validator("base_url")
    @classmethod
    def _http_url(cls, url: str | None) -> str | None:
        # refused here, with the field's name, rather than when the client is made mid-session
        if not url:
            return url
        if not url.isprintable() or any(c.isspace() for c in url):
            raise ValueError("must be one http(s) URL without spaces or control characters")
        try:
            parts = urlsplit(url)
            parts.port  # noqa: B018 (raises ValueError for a port that is not a number)
        except ValueError as exc:
            raise ValueError(f"is not a URL ({exc})") from None
        # urlsplit lowers the scheme; the client takes only lower-case http(s)://
        if not url.startswith(("http://", "https://")) or not parts.hostname:
            from perception.redaction import redact_url

            shown = redact_url(url)
            shown = shown if len(shown) <= 80 else shown[:80] + "…"
            raise ValueError(f"must be an http:// or https:// URL with a host, got {shown!r}")
        return url

    @property
    def configured(self) -> bool:
        return bool(self.base_url)

    def check_api_key(self) -> None:
        """Refuse an API key (in ``$api_key_env``) that cannot go into an HTTP header, before
        the client is made (which would raise mid-session). The key is never quoted.

        Raises
        ------
        ValueError
            Naming the variable, when its value, less surrounding whitespace (which the client
            strips), is not printable ASCII without spaces.
        """
        key = os.environ.get(self.api_key_env, "").strip()
        if key and not re.fullmatch(r"[\x21-\x7e]+", key):
            raise ValueError(f"the API key in ${self.api_key_env} must be printable ASCII "
                             "without spaces or line breaks")

    def client_options(self) -> VLMOptions:
        """The client's options (a configured ``base_url`` is required)."""
        from perception.vlm_client import VLMOptions

        if not self.configured:
            raise ValueError("the VLM has no base URL (vlm.base_url)")
        return VLMOptions(
            base_url=str(self.base_url), model=self.model, api_key_env=self.api_key_env,
            timeout=self.timeout, max_retries=self.http_retries, backoff_base=self.backoff_base,
            backoff_max=self.backoff_max, jitter=self.jitter,
            retry_after_max=self.retry_after_max, max_tokens=self.max_tokens)


class GripConfig(_Model):
    """The grip force each grasp is closed with, from the object's estimated load
    (`perception.grasp_load`; the constants in docs/calibration.md)."""

    enabled: bool = Field(False, description="set the force from the load (off: the "
                                             "platform's default force; see "
                                             "docs/calibration.md before turning it on)")
    density: float = Field(1500.0, gt=0.0, le=20000.0,
                           description="nominal density of the object's columns, kg/m^3")
    friction: float = Field(0.8, gt=0.0, le=3.0, description="pad friction coefficient")
    torsion: float = Field(0.005, gt=0.0, le=0.05,
                           description="pad torsional friction length, m")
    safety: float = Field(2.0, ge=1.0, le=10.0, description="safety factor on the force")
    min_force: float = Field(20.0, gt=0.0, description="gripper's least pad force, N")
    max_force: float = Field(235.0, gt=0.0, description="gripper's most pad force, N")

    @model_validator(mode="after")
    def _range(self) -> GripConfig:
        if self.min_force > self.max_force:
            raise ValueError(f"min_force {self.min_force} N exceeds max_force "
                             f"{self.max_force} N")
        return self

    def load_options(self) -> LoadOptions:
        from perception.grasp_load import LoadOptions

        return LoadOptions(density=self.density, friction=self.friction, torsion=self.torsion,
                           safety=self.safety, min_force=self.min_force,
                           max_force=self.max_force)


def tree_switch_names() -> list[str]:
    """The on/off switches of `TreeConfig`."""
    return [n for n, f in TreeConfig.model_fields.items() if f.annotation is bool]


def switch_settings(names: Iterable[str]) -> dict[str, bool]:
    """Tree switches as a command line names them: ``a`` turns switch a on, ``no-a`` off."""
    return {n.removeprefix("no-"): not n.startswith("no-") for n in names}


def tree_config_of(names: Iterable[str], min_grasp_quality: float | None = None
                   ) -> TreeConfig:
    """The default `TreeConfig` with the switches ``names`` (``a`` or ``no-a``) set and, when
    given, the sampler quality floor ``min_grasp_quality`` (what a benchmark's command line
    asks for)."""
    floor = {} if min_grasp_quality is None else {"min_grasp_quality": min_grasp_quality}
    return TreeConfig(**switch_settings(names), **floor)


def unknown_switches(names: Iterable[str]) -> list[str]:
    """The names (``a`` or ``no-a``) of ``names`` that are no switch of `TreeConfig`."""
    known = tree_switch_names()
    return [n for n in names if n.removeprefix("no-") not in known]


def tree_switches(tree: TreeConfig) -> dict[str, bool]:
    """Every switch of ``tree``, on or off (what a results file's header records)."""
    return {n: bool(getattr(tree, n)) for n in tree_switch_names()}


# the zero-shot switches before they were turned on by default (2026-12-21): a results file
# whose header records no ``tree_switches`` was run with these off
SWITCHES_BEFORE = {"approach_side_first": False, "lean_grasps": False,
                   "thin_part_grasps": False, "widen_ranking": False,
                   # ... and those that came later still (2026-12-21, on by default)
                   "presentable_first": False, "complete_cut_view": False,
                   "holdable_first": False,
                   # (2026-12-22, off by default)
                   "cover_parts": False, "keep_clear_first": False}


def recorded_switches(header: dict[str, Any]) -> dict[str, bool]:
    """The tree switches a results file's header says its runs had (`SWITCHES_BEFORE` and
    today's other defaults for a header from before they were recorded)."""
    if "tree_switches" in header:
        return {str(k): bool(v) for k, v in dict(header["tree_switches"]).items()}
    return {**tree_switches(TreeConfig()), **SWITCHES_BEFORE}


def switches_differing(mine: dict[str, bool], theirs: dict[str, bool]) -> str:
    """The switches ``theirs`` (a results file's) has otherwise than ``mine``, as they were
    there ("lean_grasps off, widen_ranking off"); "" when they agree."""
    return ", ".join(f"{n} {'on' if theirs.get(n) else 'off'}"
                     for n in sorted(n for n, v in mine.items() if theirs.get(n) != v))


class SessionConfig(_Model):
    object: str = "mug"
    instance: int = Field(0, ge=0)
    seed: int = Field(0, ge=0, le=2**31 - 1)
    grounder: GrounderName = "auto"
    grasps: GraspBackend = "sampler"
    selection: SelectionMode = "A3"
    vlm: VLMConfig = VLMConfig()
    sim: SimConfig = SimConfig()
    release: ReleaseConfig = ReleaseConfig()
    tree: TreeConfig = TreeConfig()
    motion: MotionConfig = MotionConfig()
    grip: GripConfig = GripConfig()

    @model_validator(mode="after")
    def _vlm_needs_url(self) -> SessionConfig:
        if self.grounder == "vlm" and not self.vlm.configured:
            raise ValueError("grounder 'vlm' needs a VLM base URL (vlm.base_url)")
        return self

    def shown(self) -> dict[str, Any]:
        """The configuration as JSON data that may be written down or printed: credentials
        in the VLM URL replaced by ``***``."""
        from perception.redaction import redact_url

        data = self.model_dump(mode="json")
        if data["vlm"].get("base_url"):
            data["vlm"]["base_url"] = redact_url(data["vlm"]["base_url"])
        return data

    def choice_options(self) -> HandoverChoiceOptions:
        """How Select grasp ranks the candidates: the selection rule and the tree's
        preferences."""
        from perception.grasp_choice import HandoverChoiceOptions

        return HandoverChoiceOptions(
            mode=self.selection, min_quality=self.tree.min_grasp_quality,
            approach_side=self.tree.approach_side_first,
            presentable=self.tree.presentable_first, widen=self.tree.widen_ranking,
            releasable=self.tree.releasable_first,
            load=self._load_options(), command_forces=self.grip.enabled,
            clear_margin=CLEAR_MARGIN if self.tree.keep_clear_first else None)

    def _load_options(self) -> LoadOptions | None:
        """The load model grasps are ranked with: the gripper's range when the force is set
        from the load, else its one force when none is asked for (`TreeConfig.holdable_first`)."""
        if self.grip.enabled:
            return self.grip.load_options()
        if self.tree.holdable_first:
            opts = self.grip.load_options()
            return replace(opts, min_force=min(opts.min_force, self.sim.grip_force),
                           max_force=self.sim.grip_force)
        return None

    @property
    def resolved_grounder(self) -> Literal["oracle", "vlm", "geometric"]:
        """The grounder that answers first; ``auto`` resolves by whether a VLM is set."""
        if self.grounder == "auto":
            return "vlm" if self.vlm.configured else "geometric"
        return self.grounder
