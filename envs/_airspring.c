/*
 * busuq: polytropic air-spring force law as a native MuJoCo actuator-bias callback, and the
 * dynamics of an orifice-connected reservoir as an actuator-dynamics callback.
 *
 * Installed as mjcb_act_bias and mjcb_act_dyn (see busuq/envs/native.py). The constants are
 * read from the model's actuator_biasprm rows (no global state), layout:
 *
 *   [0] tag: 7301 = a busuq spring (air_spring_*), 7302 = its reservoir (reservoir_*)
 *   [1] A, effective area, m^2                 [2] p_m0, absolute static pressure, Pa
 *   [3] h_m0, static height, m                 [4] lambda, polytropic index
 *   [5] p_atm, ambient pressure, Pa            [6] corner index 0-3 (FL, FR, RL, RR)
 *   [7] e = V_aux / A, the auxiliary volume as extra chamber height, m (0: none)
 *   [8] G, orifice conductance, m^3/(s Pa)     [9] 1 + activation address of the
 *                                                  reservoir state; 0: rigid or none
 *
 * Spring force on the tendon (extension d = actuator_length, positive = extension), with
 * h = h_m0 + d and, without a reservoir (prm[9] == 0),
 *
 *   F(d) = A [ p_m0 ((h_m0 + e) / (h + e))^lambda - p_atm ]         (e = 0: the paper's)
 *
 * With a reservoir, its state a (relative density s = 1 + a, 0 at rest) and the chamber's
 * relative density rho_c = (h_m0 - e a) / h give F = A [p_m0 rho_c^lambda - p_atm], and
 *
 *   da/dt = (rho_c + s) / 2 * G p_m0 (rho_c^lambda - s^lambda) / V_aux
 *
 * (compressible Hagen-Poiseuille flow; see busuq.envs.airspring). The state is advanced
 * over one physics step dt by an exponential step towards the equalised state
 * s_eq = (h_m0 + e) / (h + e) at the secant rate r = (da/dt) / (s_eq - s):
 *
 *   s' = s_eq + (s - s_eq) exp(-r dt)
 *
 * which is first-order consistent with the ODE, unconditionally stable, exactly the rigid
 * auxiliary volume as G -> inf and exactly the chamber alone at G = 0. The dynamics
 * callback returns (s' - s) / dt so that MuJoCo's Euler update lands on s'; the force of a
 * step uses s' = s + dt act_dot (the activation after the step: the convention of MuJoCo's
 * actearly, which relies on every act_dot being computed before any force).
 * busuq.envs.airspring.reservoir_step is the NumPy twin of busuq_reservoir_next (tested).
 *
 * A crushed spring (h_m0 + d <= 0) or a non-finite extension is recorded in the data's
 * userdata (written once: [0] = 1 + corner, [1] = time, [2] = height, [3] = extension),
 * which travels with the state in mujoco.rollout and mujoco.batch, and the force is
 * evaluated at a tiny positive height so that no NaN enters the solver; busuq's Python side
 * checks userdata and raises SimulationDiverged. Actuators without a tag get 0.
 *
 * busuq_act_dyn (installed as mjcb_act_dyn) dispatches on the actuator's dynprm[0]:
 *
 *   7304 = an actuator lag (the env's as-built damper or active actuator): the activation u
 *     is the applied damping coefficient / force, ctrl the command; over one physics step h
 *
 *       u' = ctrl + (u - ctrl) exp(-h / tau)          (tau = dynprm[1]; tau = 0: u' = ctrl)
 *
 *     the exact first-order lag for a command held over the step, then (dynprm[2] = R > 0)
 *     limited to |u' - u| <= R h (a force-rate limit). Returns (u' - u) / h, so that the
 *     Euler update lands on u'.
 *   7303 = the W_k comfort filter (actdim 9): activations [x (8), v_prev]; dynprm[1] the
 *     index of a numeric field holding Phi (8 x 8, row-major) then Gamma (8), dynprm[2]
 *     the dof whose velocity v is filtered (the body heave). At step n it advances the
 *     exactly discretised W_k filter by the previous step's acceleration,
 *
 *       x' = Phi x + Gamma (v - v_prev) / h,      v_prev' = v,
 *
 *     (with Euler, (v_n - v_{n-1}) / h is exactly the acceleration the integrator applied
 *     over step n - 1) and writes act_dot = (x' - x) / h, (v - v_prev) / h itself (MuJoCo
 *     leaves act_dot to a callback whose actuator has more than one activation). After a
 *     step the activations thus hold the filter state one physics step behind the time;
 *     busuq's episode core completes the last step from the current velocity.
 *   otherwise the orifice reservoir (biasprm[0] = 7302, see above).
 */
#define PY_SSIZE_T_CLEAN
#include <Python.h>
#include <math.h>
#include <mujoco/mujoco.h>

#define BUSUQ_TAG 7301.0
#define BUSUQ_RESERVOIR_TAG 7302.0
#define BUSUQ_WK_TAG 7303.0
#define BUSUQ_LAG_TAG 7304.0
#define BUSUQ_WK_STATES 8

/* The spring height h = h_m0 + d of actuator id, flagging a crushed spring. */
static mjtNum busuq_height(const mjModel* m, const mjData* d, int id, const mjtNum* prm) {
  mjtNum ext = d->actuator_length[id];
  mjtNum hm0 = prm[3];
  mjtNum h = hm0 + ext;
  if (!(h > 1e-6 * hm0) || !isfinite(ext)) {
    if (m->nuserdata >= 4 && d->userdata[0] == 0) {
      mjData* dw = (mjData*)d;  /* the flag is the only write; documented above */
      dw->userdata[0] = 1 + prm[6];
      dw->userdata[1] = d->time;
      dw->userdata[2] = h;
      dw->userdata[3] = ext;
    }
    h = 1e-6 * hm0;
  }
  return h;
}

/* The reservoir state a' after one step from a at spring height h (see above). */
static mjtNum busuq_reservoir_next(const mjtNum* prm, mjtNum a, mjtNum h, mjtNum dt) {
  mjtNum g = prm[8];
  if (!(g > 0)) {
    return a;
  }
  mjtNum hm0 = prm[3], e = prm[7], lam = prm[4];
  mjtNum s = 1 + a;
  mjtNum s_eq = (hm0 + e) / (h + e);
  mjtNum diff = s_eq - s;
  mjtNum volume = e * prm[1];
  mjtNum rate;
  if (fabs(diff) > 1e-12) {
    mjtNum rho_c = (hm0 - e * a) / h;
    mjtNum flow = 0.5 * (rho_c + s) * g * prm[2] * (pow(rho_c, lam) - pow(s, lam)) / volume;
    rate = flow / diff;
  } else {
    rate = g * lam * prm[2] * pow(s_eq, lam) * (1 + e / h) / volume;
  }
  return s_eq - 1 + (s - s_eq) * exp(-rate * dt);
}

mjtNum busuq_airspring_bias(const mjModel* m, const mjData* d, int id) {
  const mjtNum* prm = m->actuator_biasprm + (size_t)id * mjNBIAS;
  if (prm[0] != BUSUQ_TAG) {
    return 0;
  }
  mjtNum hm0 = prm[3];
  mjtNum h = busuq_height(m, d, id, prm);
  if (prm[9] < 1) {
    mjtNum e = prm[7];
    return prm[1] * (prm[2] * pow((hm0 + e) / (h + e), prm[4]) - prm[5]);
  }
  /* MuJoCo computes every act_dot before any force (the order actearly relies on), so the
   * reservoir's step is read back instead of computed twice */
  int adr = (int)prm[9] - 1;
  mjtNum a = d->act[adr] + m->opt.timestep * d->act_dot[adr];
  mjtNum rho_c = (hm0 - prm[7] * a) / h;
  return prm[1] * (prm[2] * pow(rho_c, prm[4]) - prm[5]);
}

mjtNum busuq_reservoir_dyn(const mjModel* m, const mjData* d, int id) {
  const mjtNum* prm = m->actuator_biasprm + (size_t)id * mjNBIAS;
  if (prm[0] != BUSUQ_RESERVOIR_TAG) {
    return 0;
  }
  mjtNum h = busuq_height(m, d, id, prm);
  mjtNum a = d->act[m->actuator_actadr[id]];
  mjtNum dt = m->opt.timestep;
  return (busuq_reservoir_next(prm, a, h, dt) - a) / dt;
}

/* The lag's activation rate over one step (see the header). */
static mjtNum busuq_lag_dyn(const mjModel* m, const mjData* d, int id, const mjtNum* dprm) {
  const int adr = m->actuator_actadr[id];
  const mjtNum h = m->opt.timestep;
  const mjtNum u = d->act[adr], cmd = d->ctrl[id];
  const mjtNum tau = dprm[1], rate = dprm[2];
  mjtNum next = tau > 0 ? cmd + (u - cmd) * exp(-h / tau) : cmd;
  if (rate > 0) {
    const mjtNum lim = rate * h;
    if (next - u > lim) next = u + lim;
    else if (u - next > lim) next = u - lim;
  }
  return (next - u) / h;
}

/* The W_k filter's step (see the header); writes act_dot of its 9 activations. */
static void busuq_wk_dyn(const mjModel* m, const mjData* d, int id, const mjtNum* dprm) {
  const int adr = m->actuator_actadr[id];
  const int nid = (int)dprm[1], dof = (int)dprm[2];
  if (m->actuator_actnum[id] != BUSUQ_WK_STATES + 1 || nid < 0 || nid >= m->nnumeric
      || m->numeric_size[nid] != BUSUQ_WK_STATES * (BUSUQ_WK_STATES + 1) || dof < 0
      || dof >= m->nv) {
    return; /* not a busuq W_k filter: no dynamics */
  }
  const mjtNum* phi = m->numeric_data + m->numeric_adr[nid];
  const mjtNum* gamma = phi + BUSUQ_WK_STATES * BUSUQ_WK_STATES;
  const mjtNum h = m->opt.timestep;
  const mjtNum* x = d->act + adr;
  mjtNum* xdot = ((mjData*)d)->act_dot + adr; /* this callback's own outputs */
  const mjtNum v = d->qvel[dof];
  const mjtNum accel = (v - x[BUSUQ_WK_STATES]) / h;
  for (int i = 0; i < BUSUQ_WK_STATES; i++) {
    mjtNum next = gamma[i] * accel;
    for (int j = 0; j < BUSUQ_WK_STATES; j++) next += phi[BUSUQ_WK_STATES * i + j] * x[j];
    xdot[i] = (next - x[i]) / h;
  }
  xdot[BUSUQ_WK_STATES] = accel;
}

mjtNum busuq_act_dyn(const mjModel* m, const mjData* d, int id) {
  const mjtNum* dprm = m->actuator_dynprm + (size_t)id * mjNDYN;
  if (dprm[0] == BUSUQ_LAG_TAG) {
    return busuq_lag_dyn(m, d, id, dprm);
  }
  if (dprm[0] == BUSUQ_WK_TAG) {
    busuq_wk_dyn(m, d, id, dprm);
    return 0;
  }
  return busuq_reservoir_dyn(m, d, id);
}

/*
 * A clock that always reads 0, installed as mjcb_time around busuq's own physics calls
 * (busuq.envs.native.timers_off). MuJoCo's Python bindings install a real clock there,
 * which MuJoCo reads about 30 times per mj_step to fill MjData.timer; for this small model
 * those reads are a fifth of the step's cost. With this clock MjData.timer durations read
 * 0 for those steps (the counts still advance); no simulated number changes.
 */
mjtNum busuq_no_time(void) { return 0; }

/* The MuJoCo header version this file was compiled against (checked at load time). */
int busuq_mujoco_header_version(void) { return mjVERSION_HEADER; }

/* A minimal Python module so that the shared library is importable and locatable. */
static struct PyModuleDef busuq_airspring_module = {
    PyModuleDef_HEAD_INIT, "_airspring",
    "Native polytropic air-spring callback; load with ctypes (busuq.envs.native).", -1, NULL,
};

PyMODINIT_FUNC PyInit__airspring(void) { return PyModule_Create(&busuq_airspring_module); }
