"""Find the robots installed by ``example-robot-data``: short names, URDF files, mesh folders.

example-robot-data 6.0 ships only data (URDF, SRDF, meshes); its Python loaders are a
separate distribution (DESIGN section 8). This module finds the data from the installed
distribution itself, with no network access and no hard-coded path:

1. the file list of the ``example-robot-data`` distribution (``importlib.metadata``): the
   first file under ``.../share/example-robot-data/robots/`` gives the robots folder;
2. failing that (an installation without a RECORD file), the cmeel prefix
   ``<site-packages>/cmeel.prefix/share/example-robot-data/robots`` of every ``sys.path``
   entry, then ``<sys.prefix>/share/example-robot-data/robots`` (conda, robotpkg).

Mesh URIs in the URDFs are ``package://example-robot-data/robots/<robot>_description/...``
(a few use ``package://<robot>_description/...``): :attr:`RobotFiles.package_dirs` holds the
``share`` folder and the robots folder, which resolves both forms.

Short names follow the upstream ``example_robot_data.robots_loader.ROBOTS`` table where the
files exist (``ur5``, ``panda``, ``talos_arm``, ...), with three deliberate differences:
``ur3`` maps to ``ur3_robot.urdf`` (upstream maps it to the UR5 loader, a bug), ``cassie`` is
absent (SDF only), and aliases (``xarm`` -> ``xarm7``, ``so_arm`` -> ``so100``) are accepted.
"""

from __future__ import annotations

import functools
import importlib.metadata
import sys
from dataclasses import dataclass
from pathlib import Path, PurePosixPath

from qbss_pin.errors import UnknownRobotError

_DISTRIBUTION = "example-robot-data"


@dataclass(frozen=True)
class RobotEntry:
    """One registry row: where a robot's files live relative to the robots directory.

    Attributes:
        urdf: URDF path relative to ``.../example-robot-data/robots``.
        srdf: SRDF path relative to the same directory, or ``None``.
        ee_frame: Default end-effector frame (the tool flange / TCP), or ``None`` when the
            robot is not an arm with a single obvious tip.
        kind: ``"arm"``, ``"mobile-manipulator"``, ``"humanoid"``, ``"legged"``, ``"hand"``,
            ``"aerial"`` or ``"toy"`` (informative only).
        snap: The URDF writes right angles with few digits (``rpy="1.5708 0 0"``); loading
            snaps them to exact right angles
            (:func:`~qbss_pin.model.robot_loading.snap_right_angles`).
    """

    urdf: str
    srdf: str | None = None
    ee_frame: str | None = None
    kind: str = "arm"
    snap: bool = False


@dataclass(frozen=True)
class RobotFiles:
    """The resolved files of one installed robot.

    Attributes:
        name: Registry short name (e.g. ``"ur5"``).
        urdf: Absolute path of the URDF file.
        srdf: Absolute path of the SRDF file, or ``None``.
        package_dirs: Directories for ``package://`` URIs (pass to
            ``pin.buildModelsFromUrdf(..., package_dirs=...)``).
        ee_frame: Default end-effector frame name, or ``None``.
        kind: Robot kind (see :class:`RobotEntry`).
        snap: Snap near-right-angle placements when loading (see :class:`RobotEntry`).
    """

    name: str
    urdf: Path
    srdf: Path | None
    package_dirs: tuple[Path, ...]
    ee_frame: str | None
    kind: str
    snap: bool = False


_UR = "ur_description/urdf/"
_TALOS = "talos_data/robots/"

#: Short name -> files. Defaults where a robot has several URDFs: ``ur5`` is the unlimited
#: ``ur5_robot.urdf`` (joints +-2 pi, elbow +-pi), ``ur5_limited`` the +-pi variant; ``panda``
#: is ``panda.urdf`` (mesh collision geometry), ``panda_collision`` the capsule/sphere variant;
#: ``talos_arm`` is the fixed-base left arm; ``tiago`` the one-arm Tiago with hand.
REGISTRY: dict[str, RobotEntry] = {
    # --- fixed-base arms
    "ur3": RobotEntry(_UR + "ur3_robot.urdf", None, "tool0"),
    "ur3_gripper": RobotEntry(
        _UR + "ur3_gripper.urdf", "ur_description/srdf/ur3_gripper.srdf", "tool0"
    ),
    "ur3_limited": RobotEntry(_UR + "ur3_joint_limited_robot.urdf", None, "tool0"),
    "ur5": RobotEntry(_UR + "ur5_robot.urdf", "ur_description/srdf/ur5.srdf", "tool0"),
    "ur5_gripper": RobotEntry(
        _UR + "ur5_gripper.urdf", "ur_description/srdf/ur5_gripper.srdf", "tool0"
    ),
    "ur5_limited": RobotEntry(
        _UR + "ur5_joint_limited_robot.urdf",
        "ur_description/srdf/ur5_joint_limited_robot.srdf",
        "tool0",
    ),
    "ur10": RobotEntry(_UR + "ur10_robot.urdf", None, "tool0"),
    "ur10_limited": RobotEntry(_UR + "ur10_joint_limited_robot.urdf", None, "tool0"),
    "panda": RobotEntry(
        "panda_description/urdf/panda.urdf", "panda_description/srdf/panda.srdf", "panda_hand_tcp"
    ),
    "panda_collision": RobotEntry(
        "panda_description/urdf/panda_collision.urdf",
        "panda_description/srdf/panda.srdf",
        "panda_hand_tcp",
    ),
    "kinova": RobotEntry(
        "kinova_description/robots/kinova.urdf",
        "kinova_description/srdf/kinova.srdf",
        "j2s6s200_end_effector",
    ),
    "xarm7": RobotEntry(
        "xarm_description/urdf/xarm7.urdf",
        "xarm_description/srdf/xarm7.srdf",
        "link_eef",
        snap=True,
    ),
    "z1": RobotEntry("z1_description/urdf/z1.urdf", "z1_description/srdf/z1.srdf", "gripperStator"),
    "so100": RobotEntry("so_arm_description/urdf/so100.urdf", None, "gripper"),
    "so101": RobotEntry("so_arm_description/urdf/so101.urdf", None, "gripper"),
    "talos_arm": RobotEntry(
        _TALOS + "talos_left_arm.urdf", "talos_data/srdf/talos.srdf", "gripper_left_base_link"
    ),
    "finger_edu": RobotEntry(
        "finger_edu_description/robots/finger_edu.urdf",
        "finger_edu_description/srdf/finger_edu.srdf",
        "finger_tip_link",
        "toy",
    ),
    "double_pendulum": RobotEntry(
        "double_pendulum_description/urdf/double_pendulum.urdf", None, None, "toy"
    ),
    "double_pendulum_continuous": RobotEntry(
        "double_pendulum_description/urdf/double_pendulum_continuous.urdf", None, None, "toy"
    ),
    "double_pendulum_simple": RobotEntry(
        "double_pendulum_description/urdf/double_pendulum_simple.urdf", None, None, "toy"
    ),
    "asr_twodof": RobotEntry("asr_twodof_description/urdf/TwoDofs.urdf", None, None, "toy"),
    # --- mobile manipulators and dual arms
    "baxter": RobotEntry(
        "baxter_description/urdf/baxter.urdf",
        "baxter_description/srdf/baxter_manipulation.srdf",
        None,
        "mobile-manipulator",
    ),
    "pr2": RobotEntry(
        "pr2_description/urdf/pr2.urdf", "pr2_description/srdf/pr2.srdf", None, "mobile-manipulator"
    ),
    "tiago": RobotEntry("tiago_description/robots/tiago.urdf", None, None, "mobile-manipulator"),
    "tiago_dual": RobotEntry(
        "tiago_description/robots/tiago_dual.urdf", None, None, "mobile-manipulator"
    ),
    "tiago_no_hand": RobotEntry(
        "tiago_description/robots/tiago_no_hand.urdf", None, None, "mobile-manipulator"
    ),
    "tiago_pro": RobotEntry(
        "tiago_pro_description/robots/tiago_pro.urdf", None, None, "mobile-manipulator"
    ),
    "anymal_kinova": RobotEntry(
        "anymal_b_simple_description/robots/anymal-kinova.urdf",
        "anymal_b_simple_description/srdf/anymal-kinova.srdf",
        None,
        "legged",
    ),
    "b1_z1": RobotEntry(
        "b1_description/urdf/b1-z1.urdf", "b1_description/srdf/b1-z1.srdf", None, "legged"
    ),
    "centauro": RobotEntry(
        "centauro_description/urdf/centauro.urdf",
        "centauro_description/srdf/centauro.srdf",
        None,
        "legged",
    ),
    # --- humanoids
    "talos": RobotEntry(
        _TALOS + "talos_reduced.urdf", "talos_data/srdf/talos.srdf", None, "humanoid"
    ),
    "talos_box": RobotEntry(
        _TALOS + "talos_reduced_box.urdf", "talos_data/srdf/talos.srdf", None, "humanoid"
    ),
    "talos_full": RobotEntry(
        _TALOS + "talos_full_v2.urdf", "talos_data/srdf/talos.srdf", None, "humanoid"
    ),
    "talos_full_box": RobotEntry(
        _TALOS + "talos_full_v2_box.urdf", "talos_data/srdf/talos.srdf", None, "humanoid"
    ),
    "icub": RobotEntry(
        "icub_description/robots/icub.urdf",
        "icub_description/srdf/icub.srdf",
        None,
        "humanoid",
        snap=True,
    ),
    "icub_reduced": RobotEntry(
        "icub_description/robots/icub_reduced.urdf",
        "icub_description/srdf/icub.srdf",
        None,
        "humanoid",
        snap=True,
    ),
    "romeo": RobotEntry("romeo_description/urdf/romeo.urdf", None, None, "humanoid"),
    "simple_humanoid": RobotEntry(
        "simple_humanoid_description/urdf/simple_humanoid.urdf",
        "simple_humanoid_description/srdf/simple_humanoid.srdf",
        None,
        "humanoid",
    ),
    "simple_humanoid_classical": RobotEntry(
        "simple_humanoid_description/urdf/simple_humanoid_classical.urdf",
        "simple_humanoid_description/srdf/simple_humanoid_classical.srdf",
        None,
        "humanoid",
    ),
    "g1": RobotEntry("g1_description/urdf/g1_29dof_rev_1_0.urdf", None, None, "humanoid"),
    "g1_with_hands": RobotEntry(
        "g1_description/urdf/g1_29dof_with_hand_rev_1_0.urdf", None, None, "humanoid"
    ),
    "alexander": RobotEntry(
        "alexander_description/urdf/alexander_v1.lowerBodyOnly.urdf",
        "alexander_description/srdf/alexander.srdf",
        None,
        "humanoid",
    ),
    "alex_nub_hands": RobotEntry(
        "alex_description/urdf/alex_nub_hands.urdf",
        "alex_description/srdf/alex_nub_hands.srdf",
        None,
        "humanoid",
    ),
    "alex_psyonic_hands": RobotEntry(
        "alex_description/urdf/alex_psyonic_hands.urdf",
        "alex_description/srdf/alex_psyonic_hands.srdf",
        None,
        "humanoid",
    ),
    "alex_sake_hands": RobotEntry(
        "alex_description/urdf/alex_sake_hands.urdf",
        "alex_description/srdf/alex_sake_hands.srdf",
        None,
        "humanoid",
    ),
    "human": RobotEntry("human_description/robots/human.urdf", None, None, "humanoid"),
    # --- legged
    "a1": RobotEntry("a1_description/urdf/a1.urdf", "a1_description/srdf/a1.srdf", None, "legged"),
    "b1": RobotEntry("b1_description/urdf/b1.urdf", "b1_description/srdf/b1.srdf", None, "legged"),
    "go1": RobotEntry(
        "go1_description/urdf/go1.urdf", "go1_description/srdf/go1.srdf", None, "legged"
    ),
    "go2": RobotEntry(
        "go2_description/urdf/go2.urdf", "go2_description/srdf/go2.srdf", None, "legged"
    ),
    "anymal": RobotEntry(
        "anymal_b_simple_description/robots/anymal.urdf",
        "anymal_b_simple_description/srdf/anymal.srdf",
        None,
        "legged",
    ),
    "anymal_c": RobotEntry(
        "anymal_c_simple_description/urdf/anymal.urdf",
        "anymal_c_simple_description/srdf/anymal.srdf",
        None,
        "legged",
    ),
    "laikago": RobotEntry("laikago_description/urdf/laikago.urdf", None, None, "legged"),
    "hyq": RobotEntry(
        "hyq_description/robots/hyq_no_sensors.urdf",
        "hyq_description/srdf/hyq.srdf",
        None,
        "legged",
    ),
    "solo8": RobotEntry(
        "solo_description/robots/solo.urdf", "solo_description/srdf/solo.srdf", None, "legged"
    ),
    "solo12": RobotEntry(
        "solo_description/robots/solo12.urdf", "solo_description/srdf/solo.srdf", None, "legged"
    ),
    "bolt": RobotEntry(
        "bolt_description/robots/bolt.urdf", "bolt_description/srdf/bolt.srdf", None, "legged"
    ),
    "quadruped": RobotEntry("quadruped_description/urdf/quadruped.urdf", None, None, "legged"),
    # --- hands and aerial
    "allegro_right_hand": RobotEntry(
        "allegro_hand_description/urdf/allegro_right_hand.urdf", None, None, "hand"
    ),
    "allegro_left_hand": RobotEntry(
        "allegro_hand_description/urdf/allegro_left_hand.urdf", None, None, "hand"
    ),
    "borinot": RobotEntry(
        "borinot_description/urdf/borinot_flying_arm_2.urdf",
        "borinot_description/srdf/borinot_flying_arm_2.srdf",
        None,
        "aerial",
    ),
    "hextilt": RobotEntry(
        "hextilt_description/urdf/hextilt_flying_arm_5.urdf",
        "hextilt_description/srdf/hextilt_flying_arm_5.srdf",
        None,
        "aerial",
    ),
    "hector": RobotEntry("hector_description/robots/quadrotor_base.urdf", None, None, "aerial"),
    "iris": RobotEntry("iris_description/robots/iris_simple.urdf", None, None, "aerial"),
}

#: Accepted alternative spellings -> registry name.
ALIASES: dict[str, str] = {
    "xarm": "xarm7",
    "so_arm": "so100",
    "so-100": "so100",
    "so-101": "so101",
    "franka": "panda",
    "jaco": "kinova",
    "ur5e": "ur5",  # example-robot-data has no e-series; the CB3 model is the closest
}


def _is_robots_dir(path: Path) -> bool:
    return path.is_dir() and any(
        child.name.endswith(("_description", "_data")) for child in path.iterdir()
    )


@functools.lru_cache(maxsize=1)
def robots_root() -> Path:
    """The installed ``.../share/example-robot-data/robots`` directory.

    Returns:
        Absolute path of the robots directory.

    Raises:
        UnknownRobotError: The ``example-robot-data`` distribution is not installed, or none
            of its files lies under ``share/example-robot-data/robots``.
    """
    tried: list[str] = []
    try:
        dist = importlib.metadata.distribution(_DISTRIBUTION)
    except importlib.metadata.PackageNotFoundError:
        dist = None
        tried.append(f"distribution {_DISTRIBUTION!r}: not installed")
    if dist is not None:
        for record in dist.files or ():
            parts = PurePosixPath(str(record)).parts
            for i in range(1, len(parts) - 2):
                if (
                    parts[i - 1] == "share"
                    and parts[i] == _DISTRIBUTION
                    and parts[i + 1] == "robots"
                ):
                    candidate = Path(str(dist.locate_file(PurePosixPath(*parts[: i + 2]))))
                    if _is_robots_dir(candidate):
                        return candidate.resolve()
                    tried.append(str(candidate))
                    break
            else:
                continue
            break
        else:
            tried.append(
                f"distribution {_DISTRIBUTION!r} {dist.version}: no file under "
                "share/example-robot-data/robots in its RECORD"
            )
    roots = [Path(p) / "cmeel.prefix" for p in sys.path if p] + [Path(sys.prefix)]
    for prefix in roots:
        candidate = prefix / "share" / _DISTRIBUTION / "robots"
        if _is_robots_dir(candidate):
            return candidate.resolve()
    tried.append("cmeel prefixes of sys.path and sys.prefix/share")
    raise UnknownRobotError(
        "example-robot-data models not found (tried: " + "; ".join(tried) + "); install them "
        "with `pip install example-robot-data`"
    )


def _canonical(name: str) -> str:
    key = name.strip().lower()
    return ALIASES.get(key, key)


def available_robots() -> list[str]:
    """Registry short names whose URDF is installed, sorted."""
    root = robots_root()
    return sorted(name for name, entry in REGISTRY.items() if (root / entry.urdf).is_file())


def robot_files(name: str) -> RobotFiles:
    """Resolve a robot short name (or alias) to its installed files.

    Args:
        name: Short name, case-insensitive, e.g. ``"ur5"``, ``"panda"``, ``"xarm"``.

    Returns:
        The robot's URDF, SRDF, ``package://`` directories and default end-effector frame.

    Raises:
        UnknownRobotError: The name is not in the registry, or its URDF is not installed; the
            message lists the available names.
    """
    key = _canonical(name)
    root = robots_root()
    entry = REGISTRY.get(key)
    if entry is None or not (root / entry.urdf).is_file():
        available = ", ".join(available_robots())
        why = "is not a known robot" if entry is None else f"has no URDF at {root / entry.urdf}"
        raise UnknownRobotError(f"robot {name!r} {why}; available robots: {available}")
    srdf = root / entry.srdf if entry.srdf and (root / entry.srdf).is_file() else None
    return RobotFiles(
        name=key,
        urdf=root / entry.urdf,
        srdf=srdf,
        package_dirs=(root.parent.parent, root),
        ee_frame=entry.ee_frame,
        kind=entry.kind,
        snap=entry.snap,
    )


def installed_urdfs() -> list[Path]:
    """Every ``*.urdf`` file of the installed robots (registered or not), sorted."""
    return sorted(robots_root().glob("*/*/*.urdf"))
