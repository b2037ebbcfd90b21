import os
import subprocess
import sys


def _env_after(code: str) -> dict:
    env = {k: v for k, v in os.environ.items() if not k.startswith("OMP_")}
    out = subprocess.run([sys.executable, "-c", code + "\nimport json, os; print(json.dumps(dict(os.environ)))"],
                         env=env, capture_output=True, text=True, check=True, timeout=120)
    return __import__("json").loads(out.stdout.splitlines()[-1])


#: what the library imports from others (OpenCV's own import extends LD_LIBRARY_PATH)
_DEPENDENCIES = "import cv2, numba, numpy, tqdm, yaml, serial, matplotlib"


def test_importing_the_library_changes_no_environment_variable():
    before = _env_after(_DEPENDENCIES)
    after = _env_after(_DEPENDENCIES + "; import beliefbot.localization, beliefbot.behaviors.runs, beliefbot.sim")
    assert after == before


def test_the_command_sets_passive_openmp_waits_unless_the_user_chose():
    code = "from beliefbot.tools.cli import set_up_process; set_up_process()"
    assert _env_after(code)["OMP_WAIT_POLICY"] == "PASSIVE"
    env = {**os.environ, "OMP_WAIT_POLICY": "ACTIVE"}
    out = subprocess.run([sys.executable, "-c", code + "; import os; print(os.environ['OMP_WAIT_POLICY'])"],
                         env=env, capture_output=True, text=True, check=True, timeout=120)
    assert out.stdout.strip() == "ACTIVE"
