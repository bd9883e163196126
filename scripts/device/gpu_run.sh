#!/bin/bash
# device-side runner: unpack warp, install wheels, make the source tree importable, run what is asked
set -o pipefail
bash .whl/device_unpack.sh >/dev/null 2>&1 || { echo unpack failed; exit 3; }
python3 -m pip install -q --no-index --no-deps --no-compile --target /tmp/site /root/keep/*.whl >/dev/null 2>&1
export PYTHONPATH=/tmp/site:$PWD PYTHONUNBUFFERED=1 WARP_CACHE_PATH=/tmp/warpcache IFG_WARP_NO_AOT=1
[ -e ifg_warp/kernels ] || ln -s ../kernels ifg_warp/kernels
[ -e ifg_warp/assets ] || ln -s ../assets ifg_warp/assets
python3 -c "import warp as wp; wp.init(); print(wp.get_device('cuda:0').name)"
