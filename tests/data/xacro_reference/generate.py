"""The reference URDFs of tests/test_xacro_trust.py: the expansions of third-party xacro files.

They were written by the xacro expansion *before* the safe evaluator (xacro's own eval), with
the data folder replaced by @DATA@; the test checks that the safe evaluator gives the same text.
Run from the repository root (``python tests/data/xacro_reference/generate.py``) only to add a
case, never to refresh the existing ones.
"""
import hashlib
import warnings
from pathlib import Path

DATA = Path(__file__).resolve().parents[1]
CASES = {
    "ur5_default": ("ur_description/urdf/ur5.xacro", {}),
    "ur5_safety": ("xacro_reference/ur5_safety.xacro", {}),
    "ur5_safety_right": ("xacro_reference/ur5_safety.xacro", {"prefix": "right_"}),
    "fr3_default": ("franka_description/robots/fr3/fr3.urdf.xacro", {}),
    "fr3_nohand_prefix_sc": ("franka_description/robots/fr3/fr3.urdf.xacro", {"hand": "false", "arm_prefix": "left", "with_sc": "true"}),
    "fr3_ros2_control": ("franka_description/robots/fr3/fr3.urdf.xacro", {"ros2_control": "true", "robot_ip": "172.16.0.2", "use_fake_hardware": "true"}),
    "fr3_cobot_pump": ("franka_description/robots/fr3/fr3.urdf.xacro", {"ee_id": "cobot_pump"}),
    "fer_default": ("franka_description/robots/fer/fer.urdf.xacro", {}),
    "fp3_default": ("franka_description/robots/fp3/fp3.urdf.xacro", {}),
}


def main() -> None:
    from stiffopt.description import expand_xacro, package_search_dirs

    for name, (rel, args) in CASES.items():
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            text = expand_xacro(DATA / rel, args or None, package_search_dirs())
        norm = text.replace(str(DATA), "@DATA@")
        (Path(__file__).parent / f"{name}.urdf").write_text(norm)
        print(name, len(norm), hashlib.sha256(norm.encode()).hexdigest()[:12])


if __name__ == "__main__":
    main()
