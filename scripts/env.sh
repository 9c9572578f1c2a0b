# Source me: the venv plus the colcon install, as `source /opt/ros/jazzy/setup.bash && source install/setup.bash` would.
_umm_root="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
source "$_umm_root/.venv/bin/activate"
# install/setup.bash sources the per-package hooks (AMENT_PREFIX_PATH, PYTHONPATH)
source "$_umm_root/install/setup.bash"
export UMM_ROOT="$_umm_root"
unset _umm_root
