/* The vehicle's physics sub-step loop as a PyBullet plugin: the arithmetic of the Python loop of
 * xt28_sim.vehicle.Vehicle.step (its reference, which this must equal to the last bit: tests/sim/
 * test_sim_native.py), run inside stepSimulation by the plugin API's tick callbacks, so that a control
 * period costs Python five calls of stepSimulation instead of five rounds of joint, link and contact
 * queries and motor commands.
 *
 * Before each physics step (pre-tick), while the vehicle's block is armed: the suspension law (the
 * cylinders' hinge torques; the servo references one step nearer their targets) and the wheel motors
 * (velocity motors at the speed limit with the commanded torque as their force limit, or no force for a
 * wheel already past the limit).  After each physics step (post-tick): the joint states, the actuators'
 * work, the fastest wheel, and the wheels' sensing (loads, slip and slip angle summed for the control
 * period's means; the last step's touching wheel contacts and wheel frames).
 *
 * All it reads and writes is one block of doubles owned by Python (xt28_sim.native): inputs, the state
 * carried between sub-steps, outputs.  Its fields are listed once here (FIELDS) and once there (LAYOUT);
 * the block is refused unless both lists agree, name by name and size by size.
 *
 * Only PyBullet's public C API is called, its functions looked up in the pybullet module that Python has
 * loaded (its path is the first command's text).  Build: -ffp-contract=off (no fused multiply-adds: each
 * operation rounds as Python's floats do) and -fno-builtin-sin/-cos (no sincos: the cos and sin that Python's math
 * module calls, from the same libm).
 */
#include <dlfcn.h>
#include <math.h>
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <time.h>

#ifndef XT28_API_VERSION
#error "define XT28_API_VERSION as pybullet.getAPIVersion()"
#endif

#define EXPORT __attribute__((visibility("default")))

/* ------------------------------------------------------------------ PyBullet's C API (the parts used) */
typedef void *Client, *Command, *Status;

struct PluginContext { /* b3PluginContext: its first two fields */
    Client client;
    void *user;
};

struct PluginArguments { /* b3PluginArguments */
    char text[1024];
    int n_ints;
    int ints[128];
    int n_floats;
    double floats[128];
};

struct ContactPoint { /* b3ContactPointData (an array's stride: must be exact) */
    int flags, body_a, body_b, link_a, link_b;
    double position_on_a[3], position_on_b[3], normal_on_b[3];
    double distance, normal_force;
    double friction1, friction2, friction_dir1[3], friction_dir2[3];
};

struct ContactInformation { /* b3ContactInformation */
    int n;
    struct ContactPoint *points;
};

struct JointState { /* b3JointSensorState, with room to spare */
    double position, velocity, reaction[6], motor_torque;
    double spare[32];
};

struct LinkState { /* b3LinkState, with room to spare */
    double com_position[3], com_orientation[4];
    double local_inertial_position[3], local_inertial_orientation[4];
    double frame_position[3], frame_orientation[4];
    double linear_velocity[3], angular_velocity[3];
    double spare[32];
};

enum { CONTROL_MODE_VELOCITY = 0, CONTROL_MODE_TORQUE = 1 };

static Status (*submit)(Client, Command);
static Command (*sync_bodies)(Client);
static Command (*contacts_init)(Client);
static void (*contacts_body_a)(Command, int);
static void (*contacts_get)(Client, struct ContactInformation *);
static Command (*state_init)(Client, int);
static int (*state_link_velocity)(Command, int);
static int (*joint_state)(Client, Status, int, struct JointState *);
static int (*link_state)(Client, Status, int, struct LinkState *);
static Command (*control_init)(Client, int, int);
static int (*control_force)(Command, int, double);
static int (*control_velocity)(Command, int, double);
static int (*control_kd)(Command, int, double);
static int (*control_max_force)(Command, int, double);

static int bind_api(const char *path) {
    void *lib = dlopen(path, RTLD_NOW | RTLD_NOLOAD);
    if (!lib) return -2;
#define BIND(var, name) \
    if (!(*(void **)&var = dlsym(lib, name))) return -3
    BIND(submit, "b3SubmitClientCommandAndWaitStatus");
    BIND(sync_bodies, "b3InitSyncBodyInfoCommand");
    BIND(contacts_init, "b3InitRequestContactPointInformation");
    BIND(contacts_body_a, "b3SetContactFilterBodyA");
    BIND(contacts_get, "b3GetContactPointInformation");
    BIND(state_init, "b3RequestActualStateCommandInit");
    BIND(state_link_velocity, "b3RequestActualStateCommandComputeLinkVelocity");
    BIND(joint_state, "b3GetJointState");
    BIND(link_state, "b3GetLinkState");
    BIND(control_init, "b3JointControlCommandInit2");
    BIND(control_force, "b3JointControlSetDesiredForceTorque");
    BIND(control_velocity, "b3JointControlSetDesiredVelocity");
    BIND(control_kd, "b3JointControlSetKd");
    BIND(control_max_force, "b3JointControlSetMaximumForce");
#undef BIND
    return 0;
}

/* ------------------------------------------------------------------------------- the vehicle's block */
#define N_WHEELS 6
#define N_JOINTS 14 /* 2 articulation joints, 6 arms, 6 wheels (constants.ACTUATED_JOINTS) */
#define MAX_POINTS 64

/* X(name, size), in the block's order; xt28_sim.native.LAYOUT lists the same */
#define FIELDS                                                                                             \
    X(body, 1) X(joints, 14) X(arm_dofs, 6) X(wheel_dofs, 6) X(wheel_links, 6) X(chassis_links, 3)          \
    X(spring, 1) X(damper, 1) X(force_limit, 1) X(piston_step_max, 1) X(piston_gain_dt, 1) X(pin_cx, 1)     \
    X(pin_cz, 1) X(pin_a, 1) X(dt, 1) X(speed_limit, 1) X(torque_limit, 1) X(contact_distance, 1)           \
    X(radius, 1) X(slip_guard, 1) X(hold, 6) X(armed, 1) X(braked, 1) X(piston_target, 6) X(wheel_torque, 6) \
    X(servo_ref, 6) X(arm_q, 6) X(arm_qd, 6) X(speeds, 6) X(load, 6) X(slip, 6) X(angle, 6) X(readings, 1)   \
    X(chassis, 1) X(work, 1) X(max_speed, 1) X(q, 14) X(qd, 14) X(tau, 14) X(arm_torque, 6)                 \
    X(wheel_force, 6) X(centre, 18) X(axle, 18) X(n_points, 1) X(point_wheel, 64) X(point_xyz, 192) X(seconds, 1)   \
    X(error, 1)

/* the block's error (xt28_sim.native.ERRORS): the plugin stops working on a block with one, Python raises it */
enum { NO_STATUS = 1, NO_JOINT_STATE = 2, NO_LINK_STATE = 3 };

typedef struct {
#define X(name, size) double name[size];
    FIELDS
#undef X
} Block;

static int layout_matches(const char *given) {
    char own[2048];
    size_t used = 0;
#define X(name, size) used += (size_t)snprintf(own + used, sizeof own - used, "%s:%d,", #name, size);
    FIELDS
#undef X
    return used < sizeof own && strcmp(own, given) == 0;
}

/* per client (the plugin's user pointer): the block of the vehicle stepped now, and the wheel motors'
 * state within its control period */
typedef struct {
    Block *block;
    int sent;        /* a motor setting has been sent this control period */
    int clamped[N_WHEELS];
    double sign[N_WHEELS];
} Plugin;

EXPORT int initPlugin_xt28(struct PluginContext *context) {
    context->user = calloc(1, sizeof(Plugin));
    return context->user ? XT28_API_VERSION : -1;
}

EXPORT void exitPlugin_xt28(struct PluginContext *context) {
    free(context->user);
    context->user = NULL;
}

/* ints[0] = 0: bind PyBullet's C API from the module at text;
 * ints[0] = 1: the vehicle's block at the address ints[1] (low 32 bits) | ints[2] << 32, its layout the text
 *             (after the vehicle's body is built: the plugin's client syncs its bodies here);
 * returns 0, or < 0 for an error */
EXPORT int executePluginCommand_xt28(struct PluginContext *context, const struct PluginArguments *args) {
    Plugin *plugin = (Plugin *)context->user;
    if (!plugin || args->n_ints < 1) return -1;
    switch (args->ints[0]) {
    case 0:
        return bind_api(args->text);
    case 1: {
        if (args->n_ints < 3 || !submit) return -1;
        if (!layout_matches(args->text)) return -4;
        uint64_t address = (uint64_t)(uint32_t)args->ints[1] | ((uint64_t)(uint32_t)args->ints[2] << 32);
        plugin->block = (Block *)(uintptr_t)address;
        /* the plugin's client learns the bodies (and so their joints, which reading a joint state needs) */
        submit(context->client, sync_bodies(context->client));
        return 0;
    }
    default:
        return -1;
    }
}

/* the wall time spent here while armed goes to the block's seconds (benchmarks/bench_env.py counts it as the
 * env's, not the physics') */
static double now(void) {
    struct timespec t;
    clock_gettime(CLOCK_MONOTONIC, &t);
    return (double)t.tv_sec + 1e-9 * (double)t.tv_nsec;
}

/* ---------------------------------------------------------------------------------- before a step */
static void set_suspension(Client client, Block *b) {
    const double step_max = b->piston_step_max[0], gain_dt = b->piston_gain_dt[0];
    const double k = b->spring[0], c = b->damper[0], f_max = b->force_limit[0];
    const double cx = b->pin_cx[0], cz = b->pin_cz[0], a = b->pin_a[0];
    Command command = control_init(client, (int)b->body[0], CONTROL_MODE_TORQUE);
    for (int i = 0; i < N_WHEELS; i++) {
        const double theta = b->arm_q[i], theta_dot = b->arm_qd[i];
        const double cos_t = cos(theta), sin_t = sin(theta);
        const double dx = cx + a * cos_t, dz = cz + a * sin_t;
        const double length = pow(dx * dx + dz * dz, 0.5);
        const double lever = a * (dz * cos_t - dx * sin_t) / length; /* ds/dtheta */
        const double move = gain_dt * (b->piston_target[i] - b->servo_ref[i]);
        const double ref = b->servo_ref[i] + (move > step_max ? step_max : (move < -step_max ? -step_max : move));
        b->servo_ref[i] = ref;
        double force = b->hold[i] * cos_t / lever + k * (ref - length) - c * lever * theta_dot;
        force = force > f_max ? f_max : (force < -f_max ? -f_max : force);
        b->arm_torque[i] = force * lever;
        control_force(command, (int)b->arm_dofs[i], b->arm_torque[i]);
    }
    if (!submit(client, command)) b->error[0] = NO_STATUS;
}

static void set_wheels(Client client, Plugin *plugin, Block *b) {
    const double limit = b->speed_limit[0];
    int clamped[N_WHEELS];
    double fastest = 0.0;
    if (!plugin->sent)
        for (int i = 0; i < N_WHEELS; i++) {
            const double t = b->wheel_torque[i];
            plugin->sign[i] = t > 0.0 ? 1.0 : (t < 0.0 ? -1.0 : 0.0);
        }
    for (int i = 0; i < N_WHEELS; i++) {
        const double w = fabs(b->speeds[i]);
        if (i == 0 || w > fastest) fastest = w;
    }
    for (int i = 0; i < N_WHEELS; i++) clamped[i] = fastest > limit && b->speeds[i] * plugin->sign[i] > limit;
    if (plugin->sent && memcmp(clamped, plugin->clamped, sizeof clamped) == 0) return;
    Command command = control_init(client, (int)b->body[0], CONTROL_MODE_VELOCITY);
    for (int i = 0; i < N_WHEELS; i++) {
        const int dof = (int)b->wheel_dofs[i];
        b->wheel_force[i] = clamped[i] ? 0.0 : fabs(b->wheel_torque[i]);
        control_velocity(command, dof, clamped[i] ? 0.0 : plugin->sign[i] * limit);
        control_kd(command, dof, 1.0);
        control_max_force(command, dof, b->wheel_force[i]);
    }
    if (!submit(client, command)) b->error[0] = NO_STATUS;
    memcpy(plugin->clamped, clamped, sizeof clamped);
    plugin->sent = 1;
}

EXPORT int preTickPluginCallback_xt28(struct PluginContext *context) {
    Plugin *plugin = (Plugin *)context->user;
    Block *b = plugin ? plugin->block : NULL;
    if (!b || b->armed[0] == 0.0 || b->error[0] != 0.0) return 0;
    if (b->armed[0] == 2.0) { /* a new control period: the wheel motors are set afresh at its first step */
        plugin->sent = 0;
        b->armed[0] = 1.0;
    }
    const double start = now();
    set_suspension(context->client, b);
    if (b->braked[0] == 0.0) set_wheels(context->client, plugin, b);
    b->seconds[0] += now() - start;
    return 0;
}

/* ----------------------------------------------------------------------------------- after a step */
static int wheel_of(const Block *b, int link) {
    for (int k = 0; k < N_WHEELS; k++)
        if ((int)b->wheel_links[k] == link) return k;
    return -1;
}

static int is_chassis(const Block *b, int link) {
    for (int k = 0; k < 3; k++)
        if ((int)b->chassis_links[k] == link) return 1;
    return 0;
}

/* sensors.wheel_slip_one: (slip, slip angle) of a wheel in contact */
static void wheel_slip(const double *v, const double *axle, const double *w, const double *n, double radius,
                       double guard, double *slip, double *angle) {
    double ex = axle[1] * n[2] - axle[2] * n[1], ey = axle[2] * n[0] - axle[0] * n[2],
           ez = axle[0] * n[1] - axle[1] * n[0];
    const double norm = sqrt(ex * ex + ey * ey + ez * ez);
    if (norm < 1e-6) {
        *slip = 0.0;
        *angle = 0.0;
        return;
    }
    ex = ex / norm, ey = ey / norm, ez = ez / norm;
    const double lx = n[1] * ez - n[2] * ey, ly = n[2] * ex - n[0] * ez, lz = n[0] * ey - n[1] * ex;
    const double v_fwd = v[0] * ex + v[1] * ey + v[2] * ez;
    const double v_lat = v[0] * lx + v[1] * ly + v[2] * lz;
    const double speed = fabs(v_fwd), g = guard > speed ? guard : speed;
    const double surface = (w[0] * lx + w[1] * ly + w[2] * lz) * radius;
    const double s = (v_fwd - surface) / g;
    *slip = s < -1.0 ? -1.0 : (s > 1.0 ? 1.0 : s);
    *angle = atan2(v_lat, g);
}

static void read_step(Client client, Block *b) {
    const int body = (int)b->body[0];
    Command command = state_init(client, body);
    state_link_velocity(command, 1);
    Status status = submit(client, command);
    if (!status) {
        b->error[0] = NO_STATUS;
        return;
    }
    struct JointState js;
    for (int j = 0; j < N_JOINTS; j++) {
        if (!joint_state(client, status, (int)b->joints[j], &js)) {
            b->error[0] = NO_JOINT_STATE;
            return;
        }
        b->q[j] = js.position;
        b->qd[j] = js.velocity;
        b->tau[j] = js.motor_torque;
    }
    /* the actuators' power: |torque x speed| (the arms' torques as set; a wheel without force counts 0) */
    double power = fabs(b->qd[0] * b->tau[0]) + fabs(b->qd[1] * b->tau[1]);
    for (int i = 0; i < N_WHEELS; i++) power += fabs(b->qd[2 + i] * b->arm_torque[i]);
    for (int i = 0; i < N_WHEELS; i++)
        if (b->wheel_force[i] > 0.0) power += fabs(b->qd[8 + i] * b->tau[8 + i]);
    b->work[0] += power * b->dt[0];
    double fastest = 0.0;
    for (int i = 0; i < N_WHEELS; i++) {
        b->arm_q[i] = b->q[2 + i];
        b->arm_qd[i] = b->qd[2 + i];
        b->speeds[i] = b->qd[8 + i];
        const double w = fabs(b->speeds[i]);
        if (i == 0 || w > fastest) fastest = w;
    }
    if (fastest > b->max_speed[0]) b->max_speed[0] = fastest;

    /* the wheels' sensing (Vehicle._sense) */
    struct LinkState links[N_WHEELS];
    for (int k = 0; k < N_WHEELS; k++)
        if (!link_state(client, status, (int)b->wheel_links[k], &links[k])) {
            b->error[0] = NO_LINK_STATE;
            return;
        }
    command = contacts_init(client);
    contacts_body_a(command, body);
    if (!submit(client, command)) {
        b->error[0] = NO_STATUS;
        return;
    }
    struct ContactInformation info;
    contacts_get(client, &info);
    double load[N_WHEELS] = {0}, nx[N_WHEELS] = {0}, ny[N_WHEELS] = {0}, nz[N_WHEELS] = {0};
    int chassis = 0, n_points = 0;
    for (int i = 0; i < info.n; i++) {
        const struct ContactPoint *cp = &info.points[i];
        if (cp->distance > b->contact_distance[0]) continue; /* within PyBullet's margin, not touching */
        const int k = wheel_of(b, cp->link_a);
        if (k < 0) {
            if (!chassis && is_chassis(b, cp->link_a)) chassis = 1;
            continue;
        }
        const double f = cp->normal_force;
        load[k] += f;
        nx[k] += f * cp->normal_on_b[0];
        ny[k] += f * cp->normal_on_b[1];
        nz[k] += f * cp->normal_on_b[2];
        if (n_points < MAX_POINTS) {
            b->point_wheel[n_points] = k;
            memcpy(&b->point_xyz[3 * n_points], cp->position_on_a, 3 * sizeof(double));
        }
        n_points++;
    }
    b->n_points[0] = n_points;
    for (int k = 0; k < N_WHEELS; k++) {
        const double x = links[k].com_orientation[0], y = links[k].com_orientation[1],
                     z = links[k].com_orientation[2], w = links[k].com_orientation[3];
        double *axle = &b->axle[3 * k]; /* the wheel's rotation axis (its y) in the world: column 1 of R(q) */
        axle[0] = 2 * (x * y - w * z);
        axle[1] = 1 - 2 * (x * x + z * z);
        axle[2] = 2 * (y * z + w * x);
        memcpy(&b->centre[3 * k], links[k].com_position, 3 * sizeof(double));
        const double f = load[k];
        if (f > 0.0) { /* a wheel without contact: load, slip and slip angle 0 */
            const double m = pow(nx[k] * nx[k] + ny[k] * ny[k] + nz[k] * nz[k], 0.5);
            const double normal[3] = {nx[k] / m, ny[k] / m, nz[k] / m};
            double slip, angle;
            b->load[k] += f;
            wheel_slip(links[k].linear_velocity, axle, links[k].angular_velocity, normal, b->radius[0],
                       b->slip_guard[0], &slip, &angle);
            b->slip[k] += slip;
            b->angle[k] += angle;
        }
    }
    b->readings[0] += 1.0;
    if (chassis) b->chassis[0] = 1.0;
}

EXPORT int postTickPluginCallback_xt28(struct PluginContext *context) {
    Plugin *plugin = (Plugin *)context->user;
    Block *b = plugin ? plugin->block : NULL;
    if (!b || b->armed[0] == 0.0 || b->error[0] != 0.0) return 0;
    const double start = now();
    read_step(context->client, b);
    b->seconds[0] += now() - start;
    return 0;
}
