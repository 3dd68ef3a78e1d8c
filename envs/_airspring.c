/*
 * busuq: polytropic air-spring force law as a native MuJoCo actuator-bias callback.
 *
 * Installed as mjcb_act_bias (see busuq/envs/native.py). For every actuator with
 * biastype="user" MuJoCo calls busuq_airspring_bias(m, d, id) at each physics step; the
 * constants are read from the model's actuator_biasprm row (no global state), layout:
 *
 *   [0] tag 7301 (marks a busuq polytropic spring)   [1] A, effective area, m^2
 *   [2] p_m0, absolute static pressure, Pa            [3] h_m0, static height, m
 *   [4] lambda, polytropic index                      [5] p_atm, ambient pressure, Pa
 *   [6] corner index 0-3 (FL, FR, RL, RR)
 *
 * The force on the tendon (extension d = actuator_length, positive = extension) is
 *
 *   F(d) = A [ p_m0 (h_m0 / (h_m0 + d))^lambda - p_atm ].
 *
 * A crushed spring (h_m0 + d <= 0) or a non-finite extension is recorded in the data's
 * userdata (written once: [0] = 1 + corner, [1] = time, [2] = height, [3] = extension),
 * which travels with the state in mujoco.rollout and mujoco.batch, and the force is
 * evaluated at a tiny positive height so that no NaN enters the solver; busuq's Python side
 * checks userdata and raises SimulationDiverged. Actuators without the tag get 0 force.
 */
#define PY_SSIZE_T_CLEAN
#include <Python.h>
#include <math.h>
#include <mujoco/mujoco.h>

#define BUSUQ_TAG 7301.0

mjtNum busuq_airspring_bias(const mjModel* m, const mjData* d, int id) {
  const mjtNum* prm = m->actuator_biasprm + (size_t)id * mjNBIAS;
  if (prm[0] != BUSUQ_TAG) {
    return 0;
  }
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
  return prm[1] * (prm[2] * pow(hm0 / h, prm[4]) - prm[5]);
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
