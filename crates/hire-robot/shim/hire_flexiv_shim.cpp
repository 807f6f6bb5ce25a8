// hire_flexiv_shim.cpp: the C ABI of hire_flexiv_shim.h over the Flexiv RDK v2.x.
//
// Every entry point runs its RDK calls inside `guard`, which turns each exception into an
// error code and message (as the RDK's official C# binding does), so nothing unwinds into Rust.

#include "hire_flexiv_shim.h"

#include <flexiv/rdk/gripper.hpp>
#include <flexiv/rdk/robot.hpp>

#include <array>
#include <chrono>
#include <cstdio>
#include <map>
#include <memory>
#include <stdexcept>
#include <string>
#include <thread>

namespace rdk = flexiv::rdk;

struct hire_flexiv_robot {
    std::unique_ptr<rdk::Robot> robot;
    std::unique_ptr<rdk::Gripper> gripper;
};

namespace {

/// The robot did not become operational in time.
struct Timeout : std::runtime_error {
    using std::runtime_error::runtime_error;
};

int32_t set_error(hire_flexiv_error* err, int32_t code, const char* msg) {
    if (err) {
        err->code = code;
        std::snprintf(err->message, sizeof(err->message), "%s", msg ? msg : "");
    }
    return code;
}

template <class F>
int32_t guard(hire_flexiv_error* err, F&& f) {
    try {
        f();
        return set_error(err, HIRE_FLEXIV_OK, "");
    } catch (const std::invalid_argument& e) {
        return set_error(err, HIRE_FLEXIV_ERR_INVALID_ARGUMENT, e.what());
    } catch (const std::logic_error& e) {
        return set_error(err, HIRE_FLEXIV_ERR_LOGIC, e.what());
    } catch (const Timeout& e) {
        return set_error(err, HIRE_FLEXIV_ERR_TIMEOUT, e.what());
    } catch (const std::runtime_error& e) {
        return set_error(err, HIRE_FLEXIV_ERR_RUNTIME, e.what());
    } catch (const std::exception& e) {
        return set_error(err, HIRE_FLEXIV_ERR_OTHER, e.what());
    } catch (...) {
        return set_error(err, HIRE_FLEXIV_ERR_OTHER, "unknown C++ exception");
    }
}

template <size_t N>
std::array<double, N> to_array(const double* v) {
    std::array<double, N> a {};
    for (size_t i = 0; i < N; ++i) a[i] = v[i];
    return a;
}

template <size_t N>
void from_array(const std::array<double, N>& a, double* out) {
    for (size_t i = 0; i < N; ++i) out[i] = a[i];
}

rdk::CoordType coord_of(int32_t c) {
    switch (c) {
        case HIRE_FLEXIV_COORD_WORLD: return rdk::CoordType::WORLD;
        case HIRE_FLEXIV_COORD_TCP: return rdk::CoordType::TCP;
        default: throw std::invalid_argument("unknown force-control root coordinate");
    }
}

}  // namespace

extern "C" {

uint32_t hire_flexiv_abi_version(void) { return HIRE_FLEXIV_ABI_VERSION; }

hire_flexiv_robot* hire_flexiv_connect(const char* serial, const char* gripper_name,
    double timeout_s, hire_flexiv_error* err) {
    if (!serial) {
        set_error(err, HIRE_FLEXIV_ERR_NULL, "serial number is null");
        return nullptr;
    }
    hire_flexiv_robot* out = nullptr;
    int32_t code = guard(err, [&] {
        auto h = std::make_unique<hire_flexiv_robot>();
        h->robot = std::make_unique<rdk::Robot>(std::string(serial));
        if (h->robot->fault()) {
            if (!h->robot->ClearFault()) {
                throw std::runtime_error("robot is in fault and ClearFault() failed");
            }
        }
        h->robot->Enable();
        auto t0 = std::chrono::steady_clock::now();
        while (!h->robot->operational()) {
            auto waited = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0);
            if (waited.count() > timeout_s) {
                throw Timeout("robot did not become operational in time");
            }
            std::this_thread::sleep_for(std::chrono::milliseconds(100));
        }
        if (gripper_name && gripper_name[0] != '\0') {
            h->gripper = std::make_unique<rdk::Gripper>(*h->robot);
            h->gripper->Enable(std::string(gripper_name));
        }
        out = h.release();
    });
    return code == HIRE_FLEXIV_OK ? out : nullptr;
}

void hire_flexiv_disconnect(hire_flexiv_robot* r) {
    try {
        delete r;
    } catch (...) {
    }
}

int32_t hire_flexiv_switch_mode(hire_flexiv_robot* r, int32_t mode, hire_flexiv_error* err) {
    if (!r) return set_error(err, HIRE_FLEXIV_ERR_NULL, "null robot handle");
    return guard(err, [&] {
        switch (mode) {
            case HIRE_FLEXIV_MODE_IDLE: r->robot->SwitchMode(rdk::Mode::IDLE); break;
            case HIRE_FLEXIV_MODE_NRT_CARTESIAN_MOTION_FORCE:
                r->robot->SwitchMode(rdk::Mode::NRT_CARTESIAN_MOTION_FORCE);
                break;
            case HIRE_FLEXIV_MODE_RT_CARTESIAN_MOTION_FORCE:
                r->robot->SwitchMode(rdk::Mode::RT_CARTESIAN_MOTION_FORCE);
                break;
            default: throw std::invalid_argument("unknown control mode");
        }
    });
}

int32_t hire_flexiv_set_force_control_frame(hire_flexiv_robot* r, int32_t root_coord,
    const double t_in_root[7], hire_flexiv_error* err) {
    if (!r || !t_in_root) return set_error(err, HIRE_FLEXIV_ERR_NULL, "null argument");
    return guard(err, [&] {
        r->robot->SetForceControlFrame(
            rdk::JointGroup::ARMS, coord_of(root_coord), to_array<rdk::kPoseSize>(t_in_root));
    });
}

int32_t hire_flexiv_set_force_control_axis(hire_flexiv_robot* r, const uint8_t enabled[6],
    const double max_linear_vel[3], hire_flexiv_error* err) {
    if (!r || !enabled || !max_linear_vel)
        return set_error(err, HIRE_FLEXIV_ERR_NULL, "null argument");
    return guard(err, [&] {
        std::array<bool, rdk::kCartDoF> axes {};
        for (size_t i = 0; i < rdk::kCartDoF; ++i) axes[i] = enabled[i] != 0;
        r->robot->SetForceControlAxis(
            rdk::JointGroup::ARMS, axes, to_array<rdk::kCartDoF / 2>(max_linear_vel));
    });
}

int32_t hire_flexiv_send_cartesian_motion_force(hire_flexiv_robot* r,
    const hire_flexiv_motion_force* c, hire_flexiv_error* err) {
    if (!r || !c) return set_error(err, HIRE_FLEXIV_ERR_NULL, "null argument");
    return guard(err, [&] {
        std::map<rdk::JointGroup, rdk::NrtCartesianCmd> cmds;
        cmds[rdk::JointGroup::ARMS] = rdk::NrtCartesianCmd(to_array<rdk::kPoseSize>(c->pose),
            to_array<rdk::kCartDoF>(c->wrench), to_array<rdk::kCartDoF>(c->twist),
            c->max_linear_vel, c->max_angular_vel, c->max_linear_acc, c->max_angular_acc);
        r->robot->SendCartesianMotionForce(cmds);
    });
}

int32_t hire_flexiv_stream_cartesian_motion_force(hire_flexiv_robot* r,
    const hire_flexiv_motion_force* c, hire_flexiv_error* err) {
    if (!r || !c) return set_error(err, HIRE_FLEXIV_ERR_NULL, "null argument");
    return guard(err, [&] {
        std::map<rdk::JointGroup, rdk::RtCartesianCmd> cmds;
        cmds[rdk::JointGroup::ARMS] = rdk::RtCartesianCmd(to_array<rdk::kPoseSize>(c->pose),
            to_array<rdk::kCartDoF>(c->wrench), to_array<rdk::kCartDoF>(c->twist),
            to_array<rdk::kCartDoF>(c->acc));
        r->robot->StreamCartesianMotionForce(cmds);
    });
}

int32_t hire_flexiv_read_states(hire_flexiv_robot* r, hire_flexiv_states* out,
    hire_flexiv_error* err) {
    if (!r || !out) return set_error(err, HIRE_FLEXIV_ERR_NULL, "null argument");
    return guard(err, [&] {
        auto all = r->robot->states();
        auto it = all.find(rdk::JointGroup::ARMS);
        if (it == all.end()) {
            if (all.empty()) throw std::runtime_error("robot reported no joint group states");
            it = all.begin();
        }
        const rdk::RobotStates& s = it->second;
        from_array(s.tcp_pose, out->tcp_pose);
        from_array(s.tcp_twist, out->tcp_twist);
        from_array(s.tcp_wrench_local, out->ext_wrench_tcp);
        from_array(s.tcp_wrench, out->ext_wrench_world);
        out->timestamp_ns =
            static_cast<int64_t>(s.timestamp.first) * 1000000000LL + s.timestamp.second;
        out->fault = r->robot->fault() ? 1 : 0;
        out->operational = r->robot->operational() ? 1 : 0;
    });
}

int32_t hire_flexiv_stop(hire_flexiv_robot* r, hire_flexiv_error* err) {
    if (!r) return set_error(err, HIRE_FLEXIV_ERR_NULL, "null robot handle");
    return guard(err, [&] { r->robot->Stop(); });
}

int32_t hire_flexiv_gripper_params(hire_flexiv_robot* r, double* min_width, double* max_width,
    hire_flexiv_error* err) {
    if (!r || !min_width || !max_width) return set_error(err, HIRE_FLEXIV_ERR_NULL, "null argument");
    if (!r->gripper) return set_error(err, HIRE_FLEXIV_ERR_LOGIC, "no gripper enabled");
    return guard(err, [&] {
        auto p = r->gripper->params();
        *min_width = p.min_width;
        *max_width = p.max_width;
    });
}

int32_t hire_flexiv_gripper_move(hire_flexiv_robot* r, double width, double velocity,
    double force_limit, hire_flexiv_error* err) {
    if (!r) return set_error(err, HIRE_FLEXIV_ERR_NULL, "null robot handle");
    if (!r->gripper) return set_error(err, HIRE_FLEXIV_ERR_LOGIC, "no gripper enabled");
    return guard(err, [&] { r->gripper->Move(width, velocity, force_limit); });
}

}  // extern "C"
