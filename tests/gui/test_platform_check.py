"""``mien gui`` on a machine where Qt's X11 plugin cannot start (issue 22 #1): one line naming the missing libraries
and the command that installs them, or saying no display answers — never Qt's own plugin message and an abort."""

from __future__ import annotations

import ctypes
import subprocess
import sys

import pytest

from gui.platform_check import INSTALL_LINE, debian_package, platform_problem, xcb_plugin

#: Libraries of Qt's xcb plugin that a desktop install may lack, each with its Debian package.
X11_LIBRARIES = {"libxcb-cursor.so.0": "libxcb-cursor0", "libxcb-icccm.so.4": "libxcb-icccm4",
                 "libxcb-keysyms.so.1": "libxcb-keysyms1", "libxcb-image.so.0": "libxcb-image0",
                 "libxcb-render-util.so.0": "libxcb-render-util0", "libxkbcommon-x11.so.0": "libxkbcommon-x11-0"}


def loadable(soname: str) -> bool:
    try:
        ctypes.CDLL(soname)
    except OSError:
        return False
    return True


@pytest.mark.parametrize("soname, package", [*X11_LIBRARIES.items(), ("libX11-xcb.so.1", "libx11-xcb1"),
                                             ("libdbus-1.so.3", "libdbus-1-3"), ("libEGL.so.1", "libegl1")])
def test_library_names_map_to_debian_packages(soname, package):
    assert debian_package(soname) == package


@pytest.mark.skipif(not sys.platform.startswith("linux") or xcb_plugin() is None, reason="Qt's xcb plugin is Linux's")
def test_mien_gui_names_the_missing_libraries_or_the_missing_display(tmp_path):
    """Run the real ``mien gui`` on X11 with a display no server answers at: it ends at once with exit 2 and one
    line; the libraries it names are exactly those of the list the loader cannot open here."""
    env = {"PATH": "/usr/bin:/bin", "HOME": str(tmp_path), "QT_QPA_PLATFORM": "xcb", "DISPLAY": ":9173"}
    res = subprocess.run([sys.executable, "-m", "engine.cli", "gui"], env=env, capture_output=True, text=True,
                         timeout=60, cwd=tmp_path)
    lines = res.stderr.strip().splitlines()
    assert res.returncode == 2 and len(lines) == 1, res.stderr
    missing = [s for s in X11_LIBRARIES if not loadable(s)]
    named = [s for s in X11_LIBRARIES if s in lines[0]]
    if missing:
        assert named == missing and INSTALL_LINE.split("install -y ")[1] in lines[0]
    else:
        assert named == [] and "DISPLAY=:9173" in lines[0]
    assert "Traceback" not in res.stderr and "qt.qpa" not in res.stderr


def test_other_platforms_are_left_to_qt():
    assert platform_problem({"QT_QPA_PLATFORM": "offscreen"}) is None
    assert platform_problem({"WAYLAND_DISPLAY": "wayland-0"}) is None
    if sys.platform.startswith("linux") and xcb_plugin() is not None:  # xcb without any display: always a problem
        assert "cannot start the GUI" in platform_problem({"QT_QPA_PLATFORM": "xcb"})


def test_readme_gives_the_line_mien_gui_prints():
    from pathlib import Path

    assert INSTALL_LINE in (Path(__file__).parents[2] / "README.md").read_text(encoding="utf-8")
