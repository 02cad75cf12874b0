# Sourced by the benchmarks that run Open3D beside lidarflow (chain, cluster, filter,
# segment): `open3d_venv VENV` creates the venv if needed, installs open3d-cpu 0.20.0
# and numpy, and makes `import open3d` work or stops with what is missing. The
# open3d-cpu wheel links libusb-1.0 and libgomp, which slim images lack: as root with
# apt-get it installs them (Debian's libusb-1.0-0 and libgomp1).
open3d_venv() {
    local venv=$1
    if [ ! -x "$venv/bin/python" ]; then
        python3 -m venv "$venv"
    fi
    "$venv/bin/python" -c "import open3d, numpy" 2>/dev/null && return 0
    "$venv/bin/pip" install --quiet --disable-pip-version-check "open3d-cpu==0.20.0" numpy
    "$venv/bin/python" -c "import open3d" 2>/dev/null && return 0
    if [ "$(id -u)" = 0 ] && command -v apt-get >/dev/null; then
        apt-get install -y -qq libusb-1.0-0 libgomp1 >/dev/null ||
            { apt-get update -qq && apt-get install -y -qq libusb-1.0-0 libgomp1 >/dev/null; }
    fi
    "$venv/bin/python" -c "import open3d" ||
        { echo "open3d does not import in $venv: install Debian's libusb-1.0-0 and libgomp1" >&2; exit 1; }
}
