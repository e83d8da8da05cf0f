#!/bin/sh
# librealsense2 from PyPI's pyrealsense2 wheel, for building and testing camreg's `realsense`
# feature where Intel's SDK is not packaged (Debian 12 has no librealsense2 >= 2.54). The wheel's
# extension module carries the SDK linked in and exports the whole rs2_* C API; realsense-sys
# ships pre-generated bindings and only needs pkg-config to find a `realsense2` library. So DIR
# gets a realsense2.pc, a librealsense2.so link to the module (for the linker) and a link under
# the module's soname (for the loader). At run time the module also wants libpython's symbols
# resolvable: the script prints the environment to export, LD_PRELOAD included.
#
#   eval "$(tools/realsense_from_wheel.sh PYTHON DIR)"
#   cargo test --features realsense --test realsense
#
# Users with a camera install Intel's SDK instead (README, "RealSense").
set -eu
py=$1
dir=$(mkdir -p "$2" && cd "$2" && pwd)
"$py" -m pip install -q --disable-pip-version-check pyrealsense2==2.59.1.11053 >&2
mod=$("$py" -c "import glob, os, pyrealsense2; d = os.path.dirname(pyrealsense2.__file__); print(sorted(glob.glob(os.path.join(d, 'pyrealsense2.cpython-*.so')))[0])")
soname=$(readelf -d "$mod" | sed -n 's/.*(SONAME).*\[\(.*\)\]/\1/p')
ln -sf "$mod" "$dir/librealsense2.so"
ln -sf "$mod" "$dir/$soname"
cat > "$dir/realsense2.pc" <<PC
libdir=$dir
Name: realsense2
Description: librealsense2 C API from the pyrealsense2 wheel's extension module
Version: 2.59.1
Libs: -L\${libdir} -lrealsense2
Cflags:
PC
libpython=$("$py" -c "import os, sysconfig; print(os.path.join(sysconfig.get_config_var('LIBDIR'), sysconfig.get_config_var('INSTSONAME')))")
if [ ! -e "$libpython" ]; then
  libpython=$(ldconfig -p | sed -n 's/.*libpython3\.[0-9]*\.so\.1\.0 .* => \(.*\)/\1/p' | head -n 1)
fi
echo "export PKG_CONFIG_PATH=$dir"
echo "export LD_LIBRARY_PATH=$dir\${LD_LIBRARY_PATH:+:\$LD_LIBRARY_PATH}"
echo "export CAMREG_REALSENSE_PRELOAD=$libpython"
