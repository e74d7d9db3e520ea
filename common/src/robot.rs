//! The robot's state and action vectors as trajectory datasets store them and
//! environments exchange them: their lengths and component names, shared by
//! the simulator that fills them and the dataset format that names them.

/// Length of `observation.state`: six joints, suction, the suction tip's pose.
pub const STATE_LEN: usize = 14;

/// Names of `observation.state`'s components: joint positions (radians),
/// suction (1 holding, 0 not), the tip's position (metres, world frame) and
/// orientation quaternion `[x, y, z, w]` (on the hemisphere `x >= 0`).
pub const STATE_NAMES: [&str; STATE_LEN] = [
    "shoulder_pan",
    "shoulder_lift",
    "elbow",
    "wrist_1",
    "wrist_2",
    "wrist_3",
    "suction",
    "tip_x",
    "tip_y",
    "tip_z",
    "tip_qx",
    "tip_qy",
    "tip_qz",
    "tip_qw",
];

/// Length of `action`: six joint position targets and suction.
pub const ACTION_LEN: usize = 7;

/// Names of `action`'s components: the joint positions (radians) to reach at
/// the end of the frame, and suction (1 on, 0 off).
pub const ACTION_NAMES: [&str; ACTION_LEN] = [
    "shoulder_pan",
    "shoulder_lift",
    "elbow",
    "wrist_1",
    "wrist_2",
    "wrist_3",
    "suction",
];
