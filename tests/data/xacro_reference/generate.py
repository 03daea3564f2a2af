import hashlib, json, sys, warnings
from pathlib import Path
from stiffopt.description import expand_xacro, package_search_dirs
DATA = Path("tests/data").resolve()
ERD = Path("/work/main/.venv/lib/python3.11/site-packages/cmeel.prefix/share/example-robot-data/robots")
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
out = {}
for name, (rel, args) in CASES.items():
    p = DATA / rel
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            text = expand_xacro(p, args or None, package_search_dirs())
    except Exception as e:
        print(name, "FAILED", e); continue
    norm = text.replace(str(DATA), "@DATA@")
    (Path("tests/data/xacro_reference") / f"{name}.urdf").write_text(norm)
    out[name] = hashlib.sha256(norm.encode()).hexdigest()
    print(name, len(norm), out[name][:12])
