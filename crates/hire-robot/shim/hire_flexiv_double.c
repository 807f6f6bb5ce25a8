/*
 * hire_flexiv_double.c: a test double of the hire_flexiv_shim.h ABI, so that the Rust side of
 * the Flexiv backend runs end to end without a robot or the RDK.
 *
 * The model follows the RDK's documented semantics where the Rust mapping depends on them:
 *   - commands are rejected (HIRE_FLEXIV_ERR_LOGIC) outside the matching mode;
 *   - SetForceControlAxis rejects max_linear_vel outside [0.005, 2.0] (invalid_argument);
 *   - NRT velocity/acceleration caps must be positive (invalid_argument);
 *   - the commanded wrench is the SENSED one: on a force axis the tool moves so that the
 *     sensed force approaches the target (fz = +5 N moves the tool toward -z);
 *   - states report the external wrench on the TCP, in TCP and WORLD frames.
 * Motion axes track the target pose first-order (tau = 20 ms), capped by max_linear_vel.
 * Rotation is held (the model is translational); the force frame may be rotated.
 *
 * Fault injection (hire_flexiv_double_arm_fault, hire_flexiv_double_arm_connect) models the
 * failures the real shim maps: an exception of each kind from a chosen call, a robot fault
 * (the robot stops, states report fault), an emergency stop (not operational), a lost
 * connection (every call throws runtime_error), and at connect a robot that never becomes
 * operational (HIRE_FLEXIV_ERR_TIMEOUT after timeout_s) or whose fault cannot be cleared.
 */
#define _POSIX_C_SOURCE 199309L
#include "hire_flexiv_shim.h"

#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <time.h>

struct hire_flexiv_robot {
    hire_flexiv_double_log log;
    double pos[3];
    double quat[4]; /* qw, qx, qy, qz */
    double vel[3];
    double sensed_world[3];
    double wall_z, stiffness;
    double t;
    int has_cmd;
    int has_gripper;
    int32_t fail_code;
    char fail_msg[256];
    /* The armed fault (kind 0 = none), see hire_flexiv_double_arm_fault. */
    int32_t fault_kind;
    double fault_at_s;
    uint32_t fault_calls;
    int32_t fault_code;
    int32_t fault_count;
    char fault_msg[256];
    /* Robot status as states report it. */
    int in_fault;
    int operational;
    int connected;
};

/* What the next hire_flexiv_connect on this thread does (tests run one per thread). */
static _Thread_local int32_t next_connect = HIRE_FLEXIV_DOUBLE_CONNECT_OK;

static int32_t set_err(hire_flexiv_error* err, int32_t code, const char* msg) {
    if (err) {
        err->code = code;
        snprintf(err->message, sizeof(err->message), "%s", msg ? msg : "");
    }
    return code;
}

/* The robot stops on its own (fault or emergency stop): back to IDLE, no command. */
static void robot_stops(hire_flexiv_robot* r) {
    r->log.mode = HIRE_FLEXIV_MODE_IDLE;
    r->has_cmd = 0;
    for (int i = 0; i < 3; ++i) r->vel[i] = 0.0;
}

/* The injected failure of `call` (a HIRE_FLEXIV_CALL_* bit), if any; 0 when the call goes on. */
static int32_t injected(hire_flexiv_robot* r, uint32_t call, hire_flexiv_error* err) {
    if (r->fail_code != 0) {
        int32_t c = r->fail_code;
        r->fail_code = 0;
        return set_err(err, c, r->fail_msg);
    }
    if (!r->connected)
        return set_err(err, HIRE_FLEXIV_ERR_RUNTIME, r->fault_msg);
    if (r->fault_kind == 0 || r->t + 1e-12 < r->fault_at_s) return 0;
    switch (r->fault_kind) {
        case HIRE_FLEXIV_DOUBLE_FAULT_THROW: {
            if (r->fault_calls != 0 && !(r->fault_calls & call)) return 0;
            int32_t code = r->fault_code;
            if (r->fault_count > 0 && --r->fault_count == 0) r->fault_kind = 0;
            return set_err(err, code, r->fault_msg);
        }
        case HIRE_FLEXIV_DOUBLE_FAULT_ROBOT_FAULT:
            r->fault_kind = 0;
            r->in_fault = 1;
            r->operational = 0;
            robot_stops(r);
            return 0;
        case HIRE_FLEXIV_DOUBLE_FAULT_NOT_OPERATIONAL:
            r->fault_kind = 0;
            r->operational = 0;
            robot_stops(r);
            return 0;
        case HIRE_FLEXIV_DOUBLE_FAULT_LOST_CONNECTION:
            r->fault_kind = 0;
            r->connected = 0;
            return set_err(err, HIRE_FLEXIV_ERR_RUNTIME, r->fault_msg);
        default: return 0;
    }
}

static void sleep_s(double s) {
    if (!(s > 0.0)) return;
    struct timespec ts;
    ts.tv_sec = (time_t)s;
    ts.tv_nsec = (long)((s - (double)ts.tv_sec) * 1e9);
    while (nanosleep(&ts, &ts) != 0) {
    }
}

/* v' = q v q* for a unit quaternion q = (w, x, y, z). */
static void rotate(const double q[4], const double v[3], double out[3]) {
    double w = q[0], x = q[1], y = q[2], z = q[3];
    double tx = 2.0 * (y * v[2] - z * v[1]);
    double ty = 2.0 * (z * v[0] - x * v[2]);
    double tz = 2.0 * (x * v[1] - y * v[0]);
    out[0] = v[0] + w * tx + (y * tz - z * ty);
    out[1] = v[1] + w * ty + (z * tx - x * tz);
    out[2] = v[2] + w * tz + (x * ty - y * tx);
}

static void quat_conj(const double q[4], double out[4]) {
    out[0] = q[0];
    out[1] = -q[1];
    out[2] = -q[2];
    out[3] = -q[3];
}

static int finite_n(const double* v, int n) {
    for (int i = 0; i < n; ++i)
        if (!isfinite(v[i])) return 0;
    return 1;
}

uint32_t hire_flexiv_abi_version(void) { return HIRE_FLEXIV_ABI_VERSION; }

hire_flexiv_robot* hire_flexiv_connect(const char* serial, const char* gripper_name,
    double timeout_s, hire_flexiv_error* err) {
    int32_t behavior = next_connect;
    next_connect = HIRE_FLEXIV_DOUBLE_CONNECT_OK;
    if (!serial) {
        set_err(err, HIRE_FLEXIV_ERR_NULL, "serial number is null");
        return NULL;
    }
    if (strncmp(serial, "Rizon", 5) != 0) {
        set_err(err, HIRE_FLEXIV_ERR_INVALID_ARGUMENT,
            "[test double] invalid robot serial number format (expected e.g. Rizon4s-123456)");
        return NULL;
    }
    switch (behavior) {
        case HIRE_FLEXIV_DOUBLE_CONNECT_NEVER_OPERATIONAL:
            /* The real shim polls operational() until timeout_s has passed. */
            sleep_s(timeout_s);
            set_err(err, HIRE_FLEXIV_ERR_TIMEOUT,
                "[test double] robot did not become operational in time");
            return NULL;
        case HIRE_FLEXIV_DOUBLE_CONNECT_UNCLEARABLE_FAULT:
            set_err(err, HIRE_FLEXIV_ERR_RUNTIME,
                "[test double] robot is in fault and ClearFault() failed");
            return NULL;
        case HIRE_FLEXIV_DOUBLE_CONNECT_UNREACHABLE:
            set_err(err, HIRE_FLEXIV_ERR_RUNTIME,
                "[test double] no robot with this serial number found on the network");
            return NULL;
        default: break;
    }
    hire_flexiv_robot* r = (hire_flexiv_robot*)calloc(1, sizeof(hire_flexiv_robot));
    if (!r) {
        set_err(err, HIRE_FLEXIV_ERR_OTHER, "out of memory");
        return NULL;
    }
    r->pos[0] = 0.5;
    r->pos[1] = 0.0;
    r->pos[2] = 0.3;
    r->quat[0] = 1.0;
    r->log.mode = HIRE_FLEXIV_MODE_IDLE;
    r->log.frame[3] = 1.0;
    for (int i = 0; i < 3; ++i) r->log.axis_max_vel[i] = 1.0;
    r->has_gripper = gripper_name && gripper_name[0] != '\0';
    r->log.gripper_width = 0.08;
    r->operational = 1;
    r->connected = 1;
    set_err(err, HIRE_FLEXIV_OK, "");
    return r;
}

void hire_flexiv_disconnect(hire_flexiv_robot* r) { free(r); }

int32_t hire_flexiv_switch_mode(hire_flexiv_robot* r, int32_t mode, hire_flexiv_error* err) {
    if (!r) return set_err(err, HIRE_FLEXIV_ERR_NULL, "null robot handle");
    if (injected(r, HIRE_FLEXIV_CALL_SWITCH_MODE, err)) return err->code;
    if (r->in_fault && mode != HIRE_FLEXIV_MODE_IDLE)
        return set_err(err, HIRE_FLEXIV_ERR_LOGIC, "robot is in fault: clear the fault first");
    if (!r->operational && mode != HIRE_FLEXIV_MODE_IDLE)
        return set_err(err, HIRE_FLEXIV_ERR_LOGIC, "robot is not operational");
    if (mode < HIRE_FLEXIV_MODE_IDLE || mode > HIRE_FLEXIV_MODE_RT_CARTESIAN_MOTION_FORCE)
        return set_err(err, HIRE_FLEXIV_ERR_INVALID_ARGUMENT, "unknown control mode");
    r->log.mode = mode;
    r->log.n_switch++;
    /* Entering a motion-force mode resets the force-control settings, as the RDK does. */
    r->has_cmd = 0;
    return set_err(err, HIRE_FLEXIV_OK, "");
}

static int motion_force_mode(const hire_flexiv_robot* r) {
    return r->log.mode == HIRE_FLEXIV_MODE_NRT_CARTESIAN_MOTION_FORCE
        || r->log.mode == HIRE_FLEXIV_MODE_RT_CARTESIAN_MOTION_FORCE;
}

int32_t hire_flexiv_set_force_control_frame(hire_flexiv_robot* r, int32_t root_coord,
    const double t_in_root[7], hire_flexiv_error* err) {
    if (!r || !t_in_root) return set_err(err, HIRE_FLEXIV_ERR_NULL, "null argument");
    if (injected(r, HIRE_FLEXIV_CALL_FORCE_CONTROL_FRAME, err)) return err->code;
    if (!motion_force_mode(r))
        return set_err(err, HIRE_FLEXIV_ERR_LOGIC, "robot is not in a motion-force mode");
    if (root_coord != HIRE_FLEXIV_COORD_WORLD && root_coord != HIRE_FLEXIV_COORD_TCP)
        return set_err(err, HIRE_FLEXIV_ERR_INVALID_ARGUMENT, "unknown root coordinate");
    if (!finite_n(t_in_root, 7))
        return set_err(err, HIRE_FLEXIV_ERR_INVALID_ARGUMENT, "non-finite frame");
    r->log.frame_coord = root_coord;
    memcpy(r->log.frame, t_in_root, sizeof(r->log.frame));
    r->log.n_frame++;
    return set_err(err, HIRE_FLEXIV_OK, "");
}

int32_t hire_flexiv_set_force_control_axis(hire_flexiv_robot* r, const uint8_t enabled[6],
    const double max_linear_vel[3], hire_flexiv_error* err) {
    if (!r || !enabled || !max_linear_vel) return set_err(err, HIRE_FLEXIV_ERR_NULL, "null argument");
    if (injected(r, HIRE_FLEXIV_CALL_FORCE_CONTROL_AXIS, err)) return err->code;
    if (!motion_force_mode(r))
        return set_err(err, HIRE_FLEXIV_ERR_LOGIC, "robot is not in a motion-force mode");
    for (int i = 0; i < 3; ++i)
        if (!(max_linear_vel[i] >= 0.005 && max_linear_vel[i] <= 2.0))
            return set_err(err, HIRE_FLEXIV_ERR_INVALID_ARGUMENT,
                "max_linear_vel outside the valid range [0.005, 2.0]");
    memcpy(r->log.axes, enabled, sizeof(r->log.axes));
    memcpy(r->log.axis_max_vel, max_linear_vel, sizeof(r->log.axis_max_vel));
    r->log.n_axis++;
    return set_err(err, HIRE_FLEXIV_OK, "");
}

static int32_t take_cmd(hire_flexiv_robot* r, const hire_flexiv_motion_force* c, int32_t mode,
    hire_flexiv_error* err) {
    if (r->log.mode != mode)
        return set_err(err, HIRE_FLEXIV_ERR_LOGIC, "robot is not in the correct control mode");
    if (!finite_n(c->pose, 7) || !finite_n(c->wrench, 6) || !finite_n(c->twist, 6))
        return set_err(err, HIRE_FLEXIV_ERR_INVALID_ARGUMENT, "non-finite command");
    r->log.last_cmd = *c;
    r->has_cmd = 1;
    return set_err(err, HIRE_FLEXIV_OK, "");
}

int32_t hire_flexiv_send_cartesian_motion_force(hire_flexiv_robot* r,
    const hire_flexiv_motion_force* c, hire_flexiv_error* err) {
    if (!r || !c) return set_err(err, HIRE_FLEXIV_ERR_NULL, "null argument");
    if (injected(r, HIRE_FLEXIV_CALL_SEND_CARTESIAN, err)) return err->code;
    if (!(c->max_linear_vel > 0 && c->max_angular_vel > 0 && c->max_linear_acc > 0
            && c->max_angular_acc > 0))
        return set_err(err, HIRE_FLEXIV_ERR_INVALID_ARGUMENT,
            "velocity and acceleration caps must be positive");
    int32_t code = take_cmd(r, c, HIRE_FLEXIV_MODE_NRT_CARTESIAN_MOTION_FORCE, err);
    if (code == 0) r->log.n_send++;
    return code;
}

int32_t hire_flexiv_stream_cartesian_motion_force(hire_flexiv_robot* r,
    const hire_flexiv_motion_force* c, hire_flexiv_error* err) {
    if (!r || !c) return set_err(err, HIRE_FLEXIV_ERR_NULL, "null argument");
    if (injected(r, HIRE_FLEXIV_CALL_STREAM_CARTESIAN, err)) return err->code;
    int32_t code = take_cmd(r, c, HIRE_FLEXIV_MODE_RT_CARTESIAN_MOTION_FORCE, err);
    if (code == 0) r->log.n_stream++;
    return code;
}

int32_t hire_flexiv_read_states(hire_flexiv_robot* r, hire_flexiv_states* out,
    hire_flexiv_error* err) {
    if (!r || !out) return set_err(err, HIRE_FLEXIV_ERR_NULL, "null argument");
    if (injected(r, HIRE_FLEXIV_CALL_READ_STATES, err)) return err->code;
    memset(out, 0, sizeof(*out));
    for (int i = 0; i < 3; ++i) out->tcp_pose[i] = r->pos[i];
    for (int i = 0; i < 4; ++i) out->tcp_pose[3 + i] = r->quat[i];
    for (int i = 0; i < 3; ++i) out->tcp_twist[i] = r->vel[i];
    double qc[4], f_tcp[3];
    quat_conj(r->quat, qc);
    rotate(qc, r->sensed_world, f_tcp);
    for (int i = 0; i < 3; ++i) {
        out->ext_wrench_world[i] = r->sensed_world[i];
        out->ext_wrench_tcp[i] = f_tcp[i];
    }
    out->timestamp_ns = (int64_t)llround(r->t * 1e9);
    out->fault = r->in_fault;
    out->operational = r->operational;
    return set_err(err, HIRE_FLEXIV_OK, "");
}

int32_t hire_flexiv_stop(hire_flexiv_robot* r, hire_flexiv_error* err) {
    if (!r) return set_err(err, HIRE_FLEXIV_ERR_NULL, "null robot handle");
    if (injected(r, HIRE_FLEXIV_CALL_STOP, err)) return err->code;
    r->log.n_stop++;
    r->log.mode = HIRE_FLEXIV_MODE_IDLE;
    r->has_cmd = 0;
    for (int i = 0; i < 3; ++i) r->vel[i] = 0.0;
    return set_err(err, HIRE_FLEXIV_OK, "");
}

int32_t hire_flexiv_gripper_params(hire_flexiv_robot* r, double* min_width, double* max_width,
    hire_flexiv_error* err) {
    if (!r || !min_width || !max_width) return set_err(err, HIRE_FLEXIV_ERR_NULL, "null argument");
    if (injected(r, HIRE_FLEXIV_CALL_GRIPPER, err)) return err->code;
    if (!r->has_gripper) return set_err(err, HIRE_FLEXIV_ERR_LOGIC, "no gripper enabled");
    *min_width = 0.0;
    *max_width = 0.08;
    return set_err(err, HIRE_FLEXIV_OK, "");
}

int32_t hire_flexiv_gripper_move(hire_flexiv_robot* r, double width, double velocity,
    double force_limit, hire_flexiv_error* err) {
    (void)force_limit;
    if (!r) return set_err(err, HIRE_FLEXIV_ERR_NULL, "null robot handle");
    if (injected(r, HIRE_FLEXIV_CALL_GRIPPER, err)) return err->code;
    if (!r->has_gripper) return set_err(err, HIRE_FLEXIV_ERR_LOGIC, "no gripper enabled");
    if (!(width >= 0.0 && width <= 0.08) || !(velocity > 0.0))
        return set_err(err, HIRE_FLEXIV_ERR_INVALID_ARGUMENT, "gripper width or velocity out of range");
    r->log.gripper_width = width;
    r->log.n_gripper++;
    return set_err(err, HIRE_FLEXIV_OK, "");
}

int32_t hire_flexiv_double_inspect(const hire_flexiv_robot* r, hire_flexiv_double_log* out) {
    if (!r || !out) return HIRE_FLEXIV_ERR_NULL;
    *out = r->log;
    return HIRE_FLEXIV_OK;
}

void hire_flexiv_double_set_wall(hire_flexiv_robot* r, double wall_z, double stiffness) {
    if (!r) return;
    r->wall_z = wall_z;
    r->stiffness = stiffness;
}

void hire_flexiv_double_fail_next(hire_flexiv_robot* r, int32_t code, const char* message) {
    if (!r) return;
    r->fail_code = code;
    snprintf(r->fail_msg, sizeof(r->fail_msg), "%s", message ? message : "");
}

void hire_flexiv_double_arm_fault(hire_flexiv_robot* r, int32_t kind, double at_s, uint32_t calls,
    int32_t code, int32_t count, const char* message) {
    if (!r) return;
    r->fault_kind = kind;
    r->fault_at_s = at_s;
    r->fault_calls = calls;
    r->fault_code = code;
    r->fault_count = count;
    const char* dflt = kind == HIRE_FLEXIV_DOUBLE_FAULT_LOST_CONNECTION
        ? "[test double] lost connection to the robot"
        : "[test double] injected fault";
    snprintf(r->fault_msg, sizeof(r->fault_msg), "%s", message && message[0] ? message : dflt);
}

void hire_flexiv_double_arm_connect(int32_t behavior) { next_connect = behavior; }

void hire_flexiv_double_advance(hire_flexiv_robot* r, double dt) {
    if (!r || !(dt > 0.0)) return;
    const double tau = 0.02, force_gain = 0.005;
    double v[3] = {0.0, 0.0, 0.0};
    if (r->has_cmd && motion_force_mode(r)) {
        const hire_flexiv_motion_force* c = &r->log.last_cmd;
        for (int i = 0; i < 3; ++i) v[i] = (c->pose[i] - r->pos[i]) / tau + c->twist[i];
        /* Force axes in the force frame (root WORLD): v_axis = -k (wrench_d - sensed). */
        const double* fq = &r->log.frame[3];
        double fqc[4], sensed_f[3];
        quat_conj(fq, fqc);
        rotate(fqc, r->sensed_world, sensed_f);
        for (int i = 0; i < 3; ++i) {
            if (!r->log.axes[i]) continue;
            double e_local[3] = {0.0, 0.0, 0.0}, e[3];
            e_local[i] = 1.0;
            rotate(fq, e_local, e);
            double along = v[0] * e[0] + v[1] * e[1] + v[2] * e[2];
            double want = -force_gain * (c->wrench[i] - sensed_f[i]);
            double cap = r->log.axis_max_vel[i];
            if (want > cap) want = cap;
            if (want < -cap) want = -cap;
            for (int j = 0; j < 3; ++j) v[j] += e[j] * (want - along);
        }
        double n = sqrt(v[0] * v[0] + v[1] * v[1] + v[2] * v[2]);
        double cap = r->log.mode == HIRE_FLEXIV_MODE_NRT_CARTESIAN_MOTION_FORCE ? c->max_linear_vel : 2.0;
        if (n > cap && n > 0.0)
            for (int j = 0; j < 3; ++j) v[j] *= cap / n;
    }
    for (int i = 0; i < 3; ++i) {
        r->vel[i] = v[i];
        r->pos[i] += v[i] * dt;
    }
    double pen = r->wall_z - r->pos[2];
    r->sensed_world[0] = 0.0;
    r->sensed_world[1] = 0.0;
    r->sensed_world[2] = (r->stiffness > 0.0 && pen > 0.0) ? r->stiffness * pen : 0.0;
    r->t += dt;
}
