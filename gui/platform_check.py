"""Before Qt starts on an X11 desktop: can its xcb platform plugin load, and is there a display to show on?

Without these checks a fresh Debian/Ubuntu machine meets Qt's own plugin message and an abort: the pip wheel of
PySide6 brings Qt but not the X11 libraries its xcb plugin links to (``libxcb-cursor0``, ``libxcb-icccm4``,
``libxcb-keysyms1`` are the ones a desktop often lacks). :func:`platform_problem` says, in one line, which libraries
are missing and the command that installs them (:data:`INSTALL_LINE`, also in README), or that no display can be
reached; ``mien gui`` raises it as a :class:`~engine.errors.MienError` before it creates the ``QApplication``.
"""

from __future__ import annotations

import ctypes
import os
import re
import shutil
import subprocess
import sys
from pathlib import Path

#: The Debian/Ubuntu packages a desktop may lack for Qt's xcb plugin (README's one line installs them).
X11_PACKAGES = ("libxcb-cursor0", "libxcb-icccm4", "libxcb-keysyms1", "libxcb-image0", "libxcb-render-util0",
                "libxkbcommon-x11-0")
INSTALL_LINE = "sudo apt-get install -y " + " ".join(X11_PACKAGES)


def debian_package(soname: str) -> str:
    """The Debian package that ships a library, by Debian's naming rule: ``libxcb-icccm.so.4`` → ``libxcb-icccm4``,
    ``libxkbcommon-x11.so.0`` → ``libxkbcommon-x11-0`` (a hyphen where the name ends in a digit)."""
    m = re.fullmatch(r"(.+?)\.so\.(\d+)(?:\..*)?", soname)
    if m is None:
        return soname
    name, major = m.group(1).lower(), m.group(2)
    return f"{name}-{major}" if name[-1].isdigit() else f"{name}{major}"


def xcb_plugin() -> Path | None:
    """The xcb platform plugin of the installed PySide6 (None where it has none)."""
    import PySide6

    path = Path(PySide6.__file__).parent / "Qt" / "plugins" / "platforms" / "libqxcb.so"
    return path if path.exists() else None


def missing_libraries(library: Path) -> list[str]:
    """The shared libraries ``library`` needs (directly or through its own dependencies) that the system's loader
    cannot find, by ``ldd``; where there is no ``ldd``, the first one ``dlopen`` names."""
    ldd = shutil.which("ldd")
    if ldd is not None:
        out = subprocess.run([ldd, str(library)], capture_output=True, text=True, timeout=20).stdout
        found = re.findall(r"^\s*(\S+)\s+=>\s+not found", out, flags=re.MULTILINE)
        return list(dict.fromkeys(found))
    try:
        ctypes.CDLL(str(library))
    except OSError as exc:
        m = re.search(r"(\S+\.so[\.\d]*): cannot open shared object file", str(exc))
        return [m.group(1)] if m else []
    return []


def _display_reachable(display: str) -> bool | None:
    """Whether an X server answers at ``display`` (None: libxcb itself is missing, so it cannot be asked)."""
    try:
        xcb = ctypes.CDLL("libxcb.so.1")
    except OSError:
        return None
    xcb.xcb_connect.restype = ctypes.c_void_p
    xcb.xcb_connect.argtypes = [ctypes.c_char_p, ctypes.c_void_p]
    xcb.xcb_connection_has_error.argtypes = [ctypes.c_void_p]
    xcb.xcb_disconnect.argtypes = [ctypes.c_void_p]
    conn = xcb.xcb_connect(display.encode(), None)
    try:
        return xcb.xcb_connection_has_error(conn) == 0
    finally:
        xcb.xcb_disconnect(conn)


def platform_problem(environ: dict[str, str] | None = None) -> str | None:
    """Why Qt's xcb platform could not start here (one line, with what to do), or None when it can (or when Qt
    will use another platform: not Linux, ``QT_QPA_PLATFORM`` naming another one, a Wayland session)."""
    env = os.environ if environ is None else environ
    if not sys.platform.startswith("linux"):
        return None
    platform = env.get("QT_QPA_PLATFORM", "")
    if (platform and not platform.startswith("xcb")) or (not platform and env.get("WAYLAND_DISPLAY")):
        return None
    plugin = xcb_plugin()
    if plugin is None:
        return None
    missing = missing_libraries(plugin)
    if missing:
        packages = list(dict.fromkeys([*X11_PACKAGES, *(debian_package(m) for m in missing)]))
        return (f"cannot start the GUI: Qt's X11 platform plugin needs {', '.join(missing)}, missing here; on "
                f"Debian/Ubuntu install with: sudo apt-get install -y {' '.join(packages)} "
                "(or render offscreen with --screenshot OUT.png)")
    display = env.get("DISPLAY", "")
    if not display:
        return ("cannot start the GUI: no X display (DISPLAY is not set); run it in a desktop session, "
                "or render offscreen with --screenshot OUT.png")
    if _display_reachable(display) is False:
        return (f"cannot start the GUI: no X server answers at DISPLAY={display}; run it in a desktop session, "
                "or render offscreen with --screenshot OUT.png")
    return None
