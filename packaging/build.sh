#!/usr/bin/env bash
# Build the one-folder application with PyInstaller and check it with its own --selftest.
#
#   packaging/build.sh            # from anywhere; uses the active Python (the project's venv)
#
# Output: dist/sketchanim/ (run dist/sketchanim/sketchanim), work files in build/ (both
# git-ignored). Prints the build time and the bundle size; exits non-zero when the build or the
# selftest fails. Needs: pyinstaller (pip), binutils (objdump) on Linux, a Python built with
# --enable-shared (libpython3.x.so), and, to run the bundle, the system GL/EGL packages.
set -euo pipefail
cd "$(dirname "$0")/.."
export LANG="${LANG:-C.UTF-8}"
PY="${PYTHON:-python}"

shared="$("$PY" -c 'import sysconfig; print(sysconfig.get_config_var("Py_ENABLE_SHARED") or 0)')"
if [ "$shared" != "1" ] && [ "$(uname)" = "Linux" ]; then
  echo "build.sh: $("$PY" -c 'import sys; print(sys.executable)') is not built with --enable-shared;" \
       "PyInstaller needs libpython3.x.so (pyenv: PYTHON_CONFIGURE_OPTS=--enable-shared pyenv install ...;" \
       "Debian's python3: apt-get install libpython3-dev)" >&2
  exit 2
fi
"$PY" -m PyInstaller --version >/dev/null 2>&1 || { echo "build.sh: PyInstaller is missing (pip install pyinstaller)" >&2; exit 2; }

t0=$(date +%s)
"$PY" -m PyInstaller --noconfirm --clean --log-level WARN \
  --distpath dist --workpath build pyinstaller.spec
t1=$(date +%s)

app=dist/sketchanim/sketchanim
[ -x "$app" ] || app=dist/sketchanim/sketchanim.exe
size_mb=$(du -sm dist/sketchanim | cut -f1)
files=$(find dist/sketchanim -type f | wc -l)
echo "build.sh: built $app in $((t1 - t0)) s; bundle dist/sketchanim is ${size_mb} MB in ${files} files"

# The selftest opens no window; with no display VTK renders with EGL (the selftest sets that).
export QT_QPA_PLATFORM=offscreen
t2=$(date +%s)
set +e
"$app" --selftest
rc=$?
set -e
t3=$(date +%s)
echo "build.sh: selftest of the bundle exited $rc in $((t3 - t2)) s"
exit "$rc"
