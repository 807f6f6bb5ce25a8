/*
 * hire_flexiv_shim.h: the C ABI between hire-robot (Rust) and the Flexiv RDK v2.x (C++).
 *
 * Implemented by hire_flexiv_shim.cpp against the real RDK (feature `flexiv`) and by
 * hire_flexiv_double.c, a first-order robot model (feature `flexiv-test-double`).
 *
 * Conventions (those of the RDK):
 *   - poses are [x, y, z, qw, qx, qy, qz] (m), TCP in the WORLD frame;
 *   - twists/wrenches are [x, y, z, rx, ry, rz] (m/s, rad/s, N, N m);
 *   - the commanded wrench is the wrench SENSED at the TCP, in the force-control frame:
 *     commanding fz = +5 N moves the tool toward -z until the sensed force is +5 N;
 *   - the measured external wrench is the one applied on the TCP by the environment.
 *
 * Every function catches every C++ exception and reports it in `err` (never throws, never
 * aborts); the return value is err->code (0 = success).
 */
#ifndef HIRE_FLEXIV_SHIM_H
#define HIRE_FLEXIV_SHIM_H

#include <stdint.h>

#ifdef __cplusplus
extern "C" {
#endif

#define HIRE_FLEXIV_ABI_VERSION 1u

enum hire_flexiv_code {
    HIRE_FLEXIV_OK = 0,
    HIRE_FLEXIV_ERR_NULL = 1,             /* a null handle or pointer */
    HIRE_FLEXIV_ERR_INVALID_ARGUMENT = 2, /* std::invalid_argument */
    HIRE_FLEXIV_ERR_LOGIC = 3,            /* std::logic_error (wrong mode, not enabled) */
    HIRE_FLEXIV_ERR_RUNTIME = 4,          /* std::runtime_error (not operational, comms) */
    HIRE_FLEXIV_ERR_OTHER = 5,            /* any other exception */
    HIRE_FLEXIV_ERR_TIMEOUT = 6           /* the robot did not become operational in time */
};

typedef struct hire_flexiv_error {
    int32_t code;
    char message[256];
} hire_flexiv_error;

enum hire_flexiv_mode {
    HIRE_FLEXIV_MODE_IDLE = 0,
    HIRE_FLEXIV_MODE_NRT_CARTESIAN_MOTION_FORCE = 1,
    HIRE_FLEXIV_MODE_RT_CARTESIAN_MOTION_FORCE = 2
};

enum hire_flexiv_coord {
    HIRE_FLEXIV_COORD_WORLD = 0,
    HIRE_FLEXIV_COORD_TCP = 1
};

/* One motion-force command (NrtCartesianCmd / RtCartesianCmd). */
typedef struct hire_flexiv_motion_force {
    double pose[7];   /* target TCP pose in WORLD, [x, y, z, qw, qx, qy, qz] */
    double wrench[6]; /* target wrench in the force-control frame, as sensed at the TCP */
    double twist[6];  /* target TCP twist in WORLD */
    double acc[6];    /* target TCP acceleration in WORLD (RT only) */
    double max_linear_vel;  /* m/s (NRT only) */
    double max_angular_vel; /* rad/s (NRT only) */
    double max_linear_acc;  /* m/s^2 (NRT only) */
    double max_angular_acc; /* rad/s^2 (NRT only) */
} hire_flexiv_motion_force;

typedef struct hire_flexiv_states {
    double tcp_pose[7];         /* WORLD <- TCP, [x, y, z, qw, qx, qy, qz] */
    double tcp_twist[6];        /* in WORLD */
    double ext_wrench_tcp[6];   /* external wrench on the TCP, TCP frame (tcp_wrench_local) */
    double ext_wrench_world[6]; /* the same in WORLD (tcp_wrench) */
    int64_t timestamp_ns;       /* robot clock */
    int32_t fault;
    int32_t operational;
} hire_flexiv_states;

typedef struct hire_flexiv_robot hire_flexiv_robot;

uint32_t hire_flexiv_abi_version(void);

/* Robot(serial); clear a fault; Enable(); wait until operational (timeout_s). When
 * gripper_name is non-null and non-empty, also enable that gripper. NULL on failure. */
hire_flexiv_robot* hire_flexiv_connect(const char* serial, const char* gripper_name,
    double timeout_s, hire_flexiv_error* err);
void hire_flexiv_disconnect(hire_flexiv_robot* r);

int32_t hire_flexiv_switch_mode(hire_flexiv_robot* r, int32_t mode, hire_flexiv_error* err);
/* SetForceControlFrame(ARMS, root_coord, T_in_root [x, y, z, qw, qx, qy, qz]). */
int32_t hire_flexiv_set_force_control_frame(hire_flexiv_robot* r, int32_t root_coord,
    const double t_in_root[7], hire_flexiv_error* err);
/* SetForceControlAxis(ARMS, enabled [X, Y, Z, Rx, Ry, Rz], max_linear_vel [X, Y, Z] m/s). */
int32_t hire_flexiv_set_force_control_axis(hire_flexiv_robot* r, const uint8_t enabled[6],
    const double max_linear_vel[3], hire_flexiv_error* err);
/* SendCartesianMotionForce({ARMS: NrtCartesianCmd}) in NRT_CARTESIAN_MOTION_FORCE. */
int32_t hire_flexiv_send_cartesian_motion_force(hire_flexiv_robot* r,
    const hire_flexiv_motion_force* cmd, hire_flexiv_error* err);
/* StreamCartesianMotionForce({ARMS: RtCartesianCmd}) in RT_CARTESIAN_MOTION_FORCE. */
int32_t hire_flexiv_stream_cartesian_motion_force(hire_flexiv_robot* r,
    const hire_flexiv_motion_force* cmd, hire_flexiv_error* err);
int32_t hire_flexiv_read_states(hire_flexiv_robot* r, hire_flexiv_states* out,
    hire_flexiv_error* err);
int32_t hire_flexiv_stop(hire_flexiv_robot* r, hire_flexiv_error* err);
/* Gripper::params() width range (m). */
int32_t hire_flexiv_gripper_params(hire_flexiv_robot* r, double* min_width, double* max_width,
    hire_flexiv_error* err);
/* Gripper::Move(width m, velocity m/s, force_limit N). */
int32_t hire_flexiv_gripper_move(hire_flexiv_robot* r, double width, double velocity,
    double force_limit, hire_flexiv_error* err);

/* ---- test double only (hire_flexiv_double.c) ------------------------------------------- */

typedef struct hire_flexiv_double_log {
    int32_t mode;
    int32_t frame_coord;
    double frame[7];
    uint8_t axes[6];
    double axis_max_vel[3];
    hire_flexiv_motion_force last_cmd; /* the last NRT send or RT stream */
    uint64_t n_switch, n_frame, n_axis, n_send, n_stream, n_stop, n_gripper;
    double gripper_width;
} hire_flexiv_double_log;

int32_t hire_flexiv_double_inspect(const hire_flexiv_robot* r, hire_flexiv_double_log* out);
/* A wall at z = wall_z (WORLD) below the tool with stiffness N/m (0 = none). */
void hire_flexiv_double_set_wall(hire_flexiv_robot* r, double wall_z, double stiffness);
/* Advance the model by dt seconds. */
void hire_flexiv_double_advance(hire_flexiv_robot* r, double dt);
/* Make the next call fail with `code` and `message`, as a thrown exception would. */
void hire_flexiv_double_fail_next(hire_flexiv_robot* r, int32_t code, const char* message);

/* Fault injection: what an armed fault does once model time reaches at_s. */
enum hire_flexiv_double_fault_kind {
    HIRE_FLEXIV_DOUBLE_FAULT_NONE = 0,
    /* The calls in the `calls` mask (0 = every call) throw: `code`, `message`, `count` times
     * (count <= 0: every such call from then on). */
    HIRE_FLEXIV_DOUBLE_FAULT_THROW = 1,
    /* The robot faults: it stops (mode IDLE), states report fault = 1, operational = 0, and
     * motion commands are rejected (logic_error, wrong mode). */
    HIRE_FLEXIV_DOUBLE_FAULT_ROBOT_FAULT = 2,
    /* Emergency stop: the robot stops, states report operational = 0 (no fault). */
    HIRE_FLEXIV_DOUBLE_FAULT_NOT_OPERATIONAL = 3,
    /* The connection is lost: every call from then on throws runtime_error (`message`). */
    HIRE_FLEXIV_DOUBLE_FAULT_LOST_CONNECTION = 4
};

/* The calls a HIRE_FLEXIV_DOUBLE_FAULT_THROW fault can target (bit mask). */
enum hire_flexiv_double_call {
    HIRE_FLEXIV_CALL_SWITCH_MODE = 1u << 0,
    HIRE_FLEXIV_CALL_FORCE_CONTROL_FRAME = 1u << 1,
    HIRE_FLEXIV_CALL_FORCE_CONTROL_AXIS = 1u << 2,
    HIRE_FLEXIV_CALL_SEND_CARTESIAN = 1u << 3,
    HIRE_FLEXIV_CALL_STREAM_CARTESIAN = 1u << 4,
    HIRE_FLEXIV_CALL_READ_STATES = 1u << 5,
    HIRE_FLEXIV_CALL_STOP = 1u << 6,
    HIRE_FLEXIV_CALL_GRIPPER = 1u << 7
};

/* Arm one fault (replacing any armed one) that strikes at model time at_s (s since connect,
 * advanced by hire_flexiv_double_advance). `calls`, `code`, `count` are for THROW; an empty
 * `message` gives a default one. */
void hire_flexiv_double_arm_fault(hire_flexiv_robot* r, int32_t kind, double at_s, uint32_t calls,
    int32_t code, int32_t count, const char* message);

/* What the next hire_flexiv_connect on the calling thread does. */
enum hire_flexiv_double_connect {
    HIRE_FLEXIV_DOUBLE_CONNECT_OK = 0,
    /* Enable() never makes the robot operational: HIRE_FLEXIV_ERR_TIMEOUT after timeout_s. */
    HIRE_FLEXIV_DOUBLE_CONNECT_NEVER_OPERATIONAL = 1,
    /* The robot is in a fault that ClearFault() cannot clear: HIRE_FLEXIV_ERR_RUNTIME. */
    HIRE_FLEXIV_DOUBLE_CONNECT_UNCLEARABLE_FAULT = 2,
    /* No robot answers: HIRE_FLEXIV_ERR_RUNTIME. */
    HIRE_FLEXIV_DOUBLE_CONNECT_UNREACHABLE = 3
};
void hire_flexiv_double_arm_connect(int32_t behavior);

#ifdef __cplusplus
}
#endif

#endif /* HIRE_FLEXIV_SHIM_H */
