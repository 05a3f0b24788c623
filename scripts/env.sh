# Environment for running ROS 2 from the PyPI wheels in .venv (sourced).
# Discovery stays on this machine; logs go to a writable place.
_root="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
export ROS_AUTOMATIC_DISCOVERY_RANGE=${ROS_AUTOMATIC_DISCOVERY_RANGE:-LOCALHOST}
export ROS_LOG_DIR=${ROS_LOG_DIR:-${TMPDIR:-/tmp}/mcdea_ros_logs}
export AMENT_PREFIX_PATH=${AMENT_PREFIX_PATH:-$_root/.venv}
export PATH="$_root/.venv/bin:$PATH"
mkdir -p "$ROS_LOG_DIR"
