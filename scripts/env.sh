# Source me: the venv plus the colcon install, as `source /opt/ros/jazzy/setup.bash && source install/setup.bash`
# would on a real Jazzy machine.
_umm_root="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
case $- in *u*) _umm_u=1; set +u;; *) _umm_u=0;; esac   # colcon's setup.bash is not nounset-safe
source "$_umm_root/.venv/bin/activate"
source "$_umm_root/install/setup.bash"
export UMM_ROOT="$_umm_root"
[ "$_umm_u" = 1 ] && set -u
unset _umm_root _umm_u
