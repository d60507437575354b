# SPDX-License-Identifier: GPL-3.0-or-later
"""Run BumpKit's Blender-facing core on every supported Blender: 4.2 LTS, 4.5 LTS and 5.0.

    .venv/bin/python tools/compat.py [--versions 4.2,4.5,5.0] [--setup-only] [--no-setup]
                                     [--eevee] [-- PYTEST ARGS]

For each 4.x version this makes (once) a virtual environment
``.venv-compat/<version>`` with ``bpy==<version>.*``, a numpy the wheel works
with, and pytest, and writes the same ``.pth`` for the wheel's bundled
site-packages (OpenImageIO, oslquery) as ``tools/bundle_pth.py`` does for the
main venv (the 4.2 wheel bundles neither module; the compat tests do not need
them). Version 5.0 runs in the main ``.venv``. Each then runs
``tests/blender/test_compat.py`` (registration, node groups on the unrolled and, on
5.0, repeat-zone paths, one tiny Cycles render per technique, the zip built,
installed and removed by that version's own extension system; ``--eevee`` adds
an Eevee render of POM, about a minute per version through software OpenGL),
``tests/blender/test_terminator.py`` and ``tests/blender/test_specular_weight.py``
(how this version's Cycles lights a closure, which the light split divides out).
Prints one summary
line per version; exit status 0 when every version passed, 1 otherwise.
``make test-compat`` runs this.
"""

import argparse
import os
import shutil
import subprocess
import sys
import time

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
COMPAT = os.path.join(ROOT, ".venv-compat")
MAIN_PY = os.path.join(ROOT, ".venv", "bin", "python")

# The pins each venv gets. bpy 4.2 / 4.5 are built against numpy 1.x (a numpy 2
# in the same process fails to import Blender's compiled modules).
REQUIREMENTS = {
    "4.2": ["bpy==4.2.23", "numpy==1.26.4", "pytest"],
    "4.5": ["bpy==4.5.15", "numpy==1.26.4", "pytest"],
}
STAMP = ".bumpkit-compat-installed"
#: About what one venv takes once installed (bpy 4.2: 1.0 GiB, 4.5: 0.95 GiB) plus pip's
#: download and unpack space; below this a failed install is reported as a full disk.
NEEDED_BYTES = 3 * 1024 ** 3
#: Run on every version: the Blender-facing core, and how this version's Cycles lights a closure
#: (the bump terminator term changed in 4.5; the light split follows it).
COMPAT_TESTS = ("test_compat.py", "test_terminator.py", "test_specular_weight.py")


def _python_for_venvs():
    """A Python 3.11 to base the venvs on (the bpy wheels are cp311)."""
    base = getattr(sys, "_base_executable", None) or sys.executable
    return base


def venv_python(version):
    return os.path.join(COMPAT, version, "bin", "python")


class SetupError(RuntimeError):
    """A venv could not be made; the message says which command failed and why."""


def free_bytes(path):
    """Free bytes on the file system that holds ``path`` (its nearest existing parent)."""
    while not os.path.exists(path):
        path = os.path.dirname(path)
    return shutil.disk_usage(path).free


def _step(cmd):
    """Run one set-up command; a failure raises SetupError with the tail of its own output,
    and says so when the disk is nearly full (the usual cause of a pip failure here)."""
    proc = subprocess.run(cmd, capture_output=True, text=True)
    if proc.returncode == 0:
        return
    tail = [ln for ln in (proc.stdout + proc.stderr).strip().splitlines() if ln.strip()][-3:]
    message = f"{os.path.basename(cmd[0])} {' '.join(cmd[1:])} exited {proc.returncode}"
    if tail:
        message += ": " + " | ".join(tail)
    free = free_bytes(COMPAT)
    if free < NEEDED_BYTES:
        message += (f" (only {free / 1024 ** 3:.1f} GiB free where {COMPAT} is; "
                    f"a bpy venv needs about {NEEDED_BYTES / 1024 ** 3:.0f} GiB)")
    raise SetupError(message)


def setup(version, log=print):
    """Create ``.venv-compat/<version>`` if it is missing or incomplete; returns its python."""
    if version == "5.0":
        return MAIN_PY
    folder = os.path.join(COMPAT, version)
    py = venv_python(version)
    stamp = os.path.join(folder, STAMP)
    wanted = " ".join(REQUIREMENTS[version])
    if os.path.isfile(stamp) and open(stamp, encoding="utf-8").read().strip() == wanted and os.path.isfile(py):
        return py
    log(f"[{version}] creating {folder} ({wanted})")
    os.makedirs(COMPAT, exist_ok=True)
    # Keeps the (large) venvs out of git without touching the project's .gitignore.
    with open(os.path.join(COMPAT, ".gitignore"), "w", encoding="utf-8") as fh:
        fh.write("*\n")
    try:
        _step([_python_for_venvs(), "-m", "venv", folder])
        _step([py, "-m", "pip", "install", "--quiet", "--upgrade", "pip"])
        _step([py, "-m", "pip", "install", "--quiet"] + REQUIREMENTS[version])
    except SetupError:
        # A half-made venv is a gigabyte that the next run would only remove again.
        shutil.rmtree(folder, ignore_errors=True)
        raise
    # The same launcher as the main venv: the wheel's bundled site-packages on the path.
    # The bpy 4.2 wheel has no bundled site-packages (no OpenImageIO / oslquery Python
    # modules), so there is nothing to add; the compat tests do not need them.
    proc = subprocess.run([py, os.path.join(ROOT, "tools", "bundle_pth.py")], capture_output=True, text=True)
    if proc.returncode != 0:
        log(f"[{version}] no bundled site-packages in this wheel: {(proc.stdout + proc.stderr).strip()}")
    with open(stamp, "w", encoding="utf-8") as fh:
        fh.write(wanted + "\n")
    return py


def run_tests(version, py, pytest_args=()):
    """Run COMPAT_TESTS with ``py``; returns (rc, seconds, last line of output)."""
    t0 = time.perf_counter()
    proc = subprocess.run([py, "-m", "pytest", "-q", "-p", "no:cacheprovider"]
                          + [os.path.join("tests", "blender", name) for name in COMPAT_TESTS] + list(pytest_args),
                          cwd=ROOT, capture_output=True, text=True)
    sys.stdout.write(proc.stdout)
    sys.stderr.write(proc.stderr)
    lines = [ln for ln in proc.stdout.strip().splitlines() if ln.strip()]
    return proc.returncode, time.perf_counter() - t0, (lines[-1] if lines else "(no output)")


def main(argv=None):
    argv = list(sys.argv[1:] if argv is None else argv)
    extra = []
    if "--" in argv:
        i = argv.index("--")
        argv, extra = argv[:i], argv[i + 1:]
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--versions", default="4.2,4.5,5.0")
    parser.add_argument("--setup-only", action="store_true", help="create the venvs, run nothing")
    parser.add_argument("--no-setup", action="store_true", help="use the venvs as they are")
    parser.add_argument("--eevee", action="store_true",
                        help="also render POM in Eevee (software OpenGL: about a minute per version)")
    args = parser.parse_args(argv)
    versions = [v.strip() for v in args.versions.split(",") if v.strip()]
    if args.eevee:
        os.environ["BUMPKIT_COMPAT_EEVEE"] = "1"
    unknown = [v for v in versions if v != "5.0" and v not in REQUIREMENTS]
    if unknown:
        print(f"error: unknown version(s) {', '.join(unknown)}; known: 4.2, 4.5, 5.0", file=sys.stderr)
        return 2
    results = []
    for version in versions:
        try:
            py = venv_python(version) if (args.no_setup and version != "5.0") else setup(version)
        except (SetupError, subprocess.CalledProcessError, OSError) as exc:
            results.append((version, 1, 0.0, f"setup failed: {exc}"))
            continue
        if not os.path.isfile(py):
            results.append((version, 1, 0.0, f"{py} missing (run without --no-setup)"))
            continue
        if args.setup_only:
            results.append((version, 0, 0.0, "ready"))
            continue
        print(f"== Blender {version} ({py})", flush=True)
        rc, seconds, last = run_tests(version, py, extra)
        results.append((version, rc, seconds, last))
    print("\ncompatibility summary:")
    for version, rc, seconds, last in results:
        print(f"  Blender {version}: {'ok' if rc == 0 else 'FAILED'} ({seconds:.0f} s) {last}")
    return 0 if all(rc == 0 for _v, rc, _s, _l in results) else 1


if __name__ == "__main__":
    sys.exit(main())
