"""``colcon build`` of the package: installed executables, ament index marker, share files, and
each executable starts and answers ``--ros-args`` parameters (a bad value is refused with
the parameter's name; a good one starts the node).

Skipped when colcon is not installed (``make setup`` installs it from PyPI: colcon-core
colcon-ros colcon-python-setup-py colcon-common-extensions ros-jazzy-ament-package).
"""

import glob
import os
import shutil
import signal
import subprocess
import sys
import time

import pytest

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
EXECUTABLES = ("controller", "planner", "sim_bridge", "recorder")
#: A line each node logs once it is running.
STARTED = {"controller": "] [controller]: controller: ", "planner": "] [planner]: planner: ",
           "sim_bridge": "] [sim_bridge]: sim_bridge: ", "recorder": "recording to"}


def _read_until(p, text: str, timeout: float) -> list:
    """Lines of ``p``'s output up to the first holding ``text`` (fails after ``timeout``)."""
    import queue
    import threading

    q = queue.Queue()

    def reader():
        for line in iter(p.stdout.readline, ""):
            q.put(line)
            if text in line:
                return
        q.put(None)

    threading.Thread(target=reader, daemon=True).start()
    lines, t_end = [], time.monotonic() + timeout
    while time.monotonic() < t_end:
        try:
            line = q.get(timeout=0.5)
        except queue.Empty:
            continue
        if line is None:
            break
        lines.append(line)
        if text in line:
            return lines
    raise AssertionError(f"no {text!r} within {timeout:g} s: {''.join(lines)[-3000:]}")
SOURCES = ("package.xml", "setup.py", "setup.cfg", "resource", "hipbi_ros", "sim_bridge",
           "config", "launch")


def _colcon():
    exe = os.path.join(os.path.dirname(sys.executable), "colcon")
    if not os.path.exists(exe):
        pytest.skip("colcon not installed in this venv (make setup installs it from PyPI)")
    return exe


@pytest.fixture(scope="module")
def install(tmp_path_factory):
    colcon = _colcon()
    ws = tmp_path_factory.mktemp("ws")
    src = ws / "src" / "hipbi_ros"
    src.mkdir(parents=True)
    for name in SOURCES:  # a clean copy: no build/ or egg-info of the source tree
        p = os.path.join(ROOT, name)
        if os.path.isdir(p):
            shutil.copytree(p, src / name, ignore=shutil.ignore_patterns("__pycache__"))
        elif os.path.exists(p):
            shutil.copy(p, src / name)
    env = dict(os.environ, PATH=os.path.dirname(sys.executable) + os.pathsep
               + os.environ.get("PATH", ""))
    r = subprocess.run([colcon, "build", "--base-paths", "src"], cwd=ws, env=env,
                       capture_output=True, text=True, timeout=240)
    assert r.returncode == 0, r.stdout + r.stderr
    return ws / "install"


def _env(install):
    site = glob.glob(str(install / "hipbi_ros" / "lib" / "python3*" / "site-packages"))
    env = dict(os.environ)
    env["AMENT_PREFIX_PATH"] = str(install / "hipbi_ros")  # what setup.bash would set
    env["PYTHONPATH"] = os.pathsep.join(site)  # and not the source tree
    return env


def test_colcon_build_installs_executables_index_marker_and_share_files(install):
    lib = install / "hipbi_ros" / "lib" / "hipbi_ros"
    for exe in EXECUTABLES:
        assert os.access(lib / exe, os.X_OK), exe
    share = install / "hipbi_ros" / "share"
    assert (share / "ament_index" / "resource_index" / "packages" / "hipbi_ros").is_file()
    assert (share / "hipbi_ros" / "package.xml").is_file()
    assert (share / "hipbi_ros" / "config" / "box.yaml").is_file()
    assert (share / "hipbi_ros" / "config" / "maze.yaml").is_file()
    assert (share / "hipbi_ros" / "launch" / "hipbi.launch.py").is_file()


@pytest.mark.parametrize("exe", EXECUTABLES)
def test_installed_executable_answers_ros_args(install, exe):
    path = str(install / "hipbi_ros" / "lib" / "hipbi_ros" / exe)
    env = _env(install)
    bad, name = (("recorder.storage:=tape", "recorder.storage") if exe == "recorder"
                 else ("controller.rate:=-1.0", "controller.rate"))
    extra = ["-p", "recorder.output:=/nonexistent/never/bag"] if exe == "recorder" else []
    r = subprocess.run([path, "--ros-args", "-p", bad, *extra], env=env, capture_output=True,
                       text=True, timeout=60)
    assert r.returncode == 2 and name in r.stdout + r.stderr, r.stdout + r.stderr
    # A good value: the node starts (from the installed share/ config) and stops on SIGINT.
    good = (["-p", "recorder.output:=" + str(install.parent / f"bag_{exe}")]
            if exe == "recorder" else ["-p", "scenario:=maze", "-p", "controller.rate:=100.0"])
    p = subprocess.Popen([path, "--ros-args", *good], env=env, stdout=subprocess.PIPE,
                         stderr=subprocess.STDOUT, text=True)
    # Up and running: its start-up line (the first start of a fresh install compiles the
    # numba kernels of the controller and the planner: up to a minute on a loaded machine).
    lines = _read_until(p, STARTED[exe], timeout=180.0)
    assert p.poll() is None, "".join(lines)
    time.sleep(0.5)
    p.send_signal(signal.SIGINT)
    out, _ = p.communicate(timeout=20)
    assert p.returncode == 0, "".join(lines) + out
