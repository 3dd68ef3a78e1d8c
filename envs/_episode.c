/*
 * busuq: the per-step episode arithmetic of BusAirSuspension-v0 in native code.
 *
 * EpisodeCore (envs/episode.py) keeps, per row (bus), the state vector
 *
 *   S = [qpos (7), qvel (7), qvel_prev (7), road (4), filter states (nflt), mass_estimate
 *        (1), W_k activations (9) (, speed (1), preview (npv) with a road preview)
 *        (, the full state's extras: the true preview (npvt), the applied actuator values
 *        (nlag), the pending commands (npend))]
 *
 * and a constant matrix M such that Y = S M holds the observation, the deflections, the
 * wheel loads, the W_k-weighted CG acceleration and the core's filter states' next values
 * (the leaky velocity integrators of the as-built sensors; none in the ideal env). The W_k
 * filter itself runs at the physics step inside MuJoCo (its activations, envs/_airspring.c);
 * S holds them as MuJoCo leaves them. These two functions do, for all rows, what the NumPy
 * expressions documented in EpisodeCore do, without the ~40 small NumPy calls per step
 * (they are the single env's main cost):
 *
 *   busuq_core_controls: validate the actions, write damper coefficients / actuator
 *     forces (through the transport delay's FIFO of commands, if any) and road slopes into
 *     the MuJoCo controls, return the road at the step's end.
 *   busuq_core_observe: advance S, Y = S M (M stored by columns, zeros skipped), the
 *     filter states, the reward terms, termination, truncation and the float32 observation
 *     (plus the episode's sensor noise, if any).
 *
 * The specification of this arithmetic is the plain NumPy step of envs/episode_reference.py
 * (tests/envs/test_episode_reference.py checks the two agree step by step).
 *
 * All arrays are owned by NumPy (C-contiguous float64 unless said), their addresses set
 * once in a busuq_core struct built by busuq/envs/episode_native.py (NativeCore). No global
 * state; the functions are re-entrant. Loaded with ctypes (which releases the GIL for the
 * call) from its own extension module, busuq.envs._episode.
 */
#define PY_SSIZE_T_CLEAN
#include <Python.h>
#include <math.h>
#include <stdint.h>
#include <mujoco/mujoco.h>

#define NQ 7
#define NCORNER 4
#define NQUAD 9   /* -deflection (4), wheel load (4), W_k acceleration (1) */
#define NCHECK 12 /* deflection (4), -deflection (4), wheel load (4) */
#define NTERM 5   /* comfort, road_holding, travel, energy, termination */

#define NSENSOR 20 /* the sensor entries, first in every observation */
#define NWK 9      /* the W_k filter's activations */

typedef struct {
  /* sizes */
  int64_t n, ns, ny, obs_dim, nflt, horizon, semi;
  /* S column offsets; s_pv the first of the npv speed-and-preview columns (npv = 0: none) */
  int64_t s_qp, s_qv, s_qvp, s_rd, s_flt, s_wka, s_pv, npv;
  /* Y column offsets */
  int64_t y_flt, y_quad, y_check, y_wk;
  /* the W_k filter's first activation in MuJoCo's act; the transport delay (control
     periods; 0: none) */
  int64_t a_wk, delay;
  /* the full state's extras (sizes 0: none): the true preview's columns (from the table
     preview_true), the lagged actuators' applied values (from act at a_lag), the pending
     commands (from the FIFO, the next to apply first) */
  int64_t s_pvt, npvt, s_lag, nlag, a_lag, s_pend, npend;
  /* control layout: first index of the 4 dampers, 4 active forces, 4 tyre slopes */
  int64_t damper0, active0, tyre0;
  /* M by columns: column j uses entries m_ptr[j] .. m_ptr[j+1]-1 of m_row / m_val */
  const int64_t* m_ptr;
  const int64_t* m_row;
  const double* m_val;
  /* scalars */
  double c0, c1, fmax, inv_dt, energy_w, penalty;
  /* per-row arrays */
  double* S;                /* (n, ns) */
  double* Y;                /* (n, ny) */
  const double* quad_scale; /* (n, 9) */
  const double* W;          /* (9, 3) */
  const double* check_thr;  /* (n, 12) */
  double* terms;            /* (n, 5) */
  double* reward;           /* (n,) */
  const double* road;       /* (n, horizon + 1, 4) */
  int64_t* k;               /* (n,) */
  const double* obs_lo;     /* (obs_dim,) */
  const double* obs_hi;     /* (obs_dim,) */
  const double* preview;    /* (n, horizon + 1, npv): the speed and the preview of each step */
  const double* noise;      /* (n, horizon + 1, NSENSOR) sensor noise per step, or NULL */
  double* fifo;             /* (n, delay, 4) the commands on their way (delay > 0) */
  const double* preview_true; /* (n, horizon + 1, npvt) the noise-free preview, or NULL */
  const int64_t* end_k;     /* (n,) the last step of each row's episode (truncation) */
} busuq_core;

/* Index of the first action entry that is NaN or outside [-1, 1], plus 1; 0 if none. */
int64_t busuq_check_actions(const double* a, int64_t count) {
  for (int64_t i = 0; i < count; i++) {
    if (!(a[i] >= -1.0 && a[i] <= 1.0)) return i + 1;
  }
  return 0;
}

/*
 * Controls of m rows: row j of a (m, 4) and of q1 (m, 4) belong to core row r = rows[j]
 * (rows == NULL: r = j), whose controls are row r of ctrl (row stride ctrl_stride). Writes
 * the road at the end of the step to q1. With a transport delay d, the command of step k
 * goes into slot k mod d of the row's FIFO and the controls get the slot's previous
 * command (that of step k - d). Returns busuq_check_actions(a, 4 m): nothing is written if
 * it is not 0.
 */
int64_t busuq_core_controls(const busuq_core* c, const double* a, double* ctrl,
                            int64_t ctrl_stride, const int64_t* rows, int64_t m,
                            double* q1) {
  int64_t bad = busuq_check_actions(a, NCORNER * m);
  if (bad) return bad;
  const int64_t hp1 = c->horizon + 1;
  const double half = 0.5 * (c->c1 - c->c0);
  for (int64_t j = 0; j < m; j++) {
    const int64_t r = rows ? rows[j] : j;
    const double* aj = a + NCORNER * j;
    double* cj = ctrl + ctrl_stride * r;
    const int64_t k = c->k[r];
    const double* q0r = c->road + (r * hp1 + k) * NCORNER;
    const double* q1r = q0r + NCORNER;
    double* slot = c->delay ? c->fifo + (r * c->delay + k % c->delay) * NCORNER : NULL;
    for (int i = 0; i < NCORNER; i++) {
      double cmd = c->semi ? c->c0 + (aj[i] + 1.0) * half : aj[i] * c->fmax;
      if (slot) {
        const double due = slot[i];
        slot[i] = cmd;
        cmd = due;
      }
      cj[(c->semi ? c->damper0 : c->active0) + i] = cmd;
      cj[c->tyre0 + i] = (q1r[i] - q0r[i]) * c->inv_dt;
      q1[NCORNER * j + i] = q1r[i];
    }
  }
  return 0;
}

/*
 * One step of all n rows from the new state: qpos, qvel (n, 7) and act (n, na) with row
 * strides, road_q (n, 4), a (n, 4) the commanded actions (energy term; may be NULL).
 * Writes obs (n, obs_dim) float32, terminated and truncated (n,) uint8, and the core's S,
 * Y, terms, reward, k. The speed and preview columns of S get row min(k + 1, horizon) of
 * the row's speed-and-preview table; the observation's sensor entries get row min(k + 1, horizon) of its
 * noise table (if any). Returns the number of rows whose new S is not finite.
 */
int64_t busuq_core_observe(busuq_core* c, const double* qpos, int64_t qpos_stride,
                           const double* qvel, int64_t qvel_stride, const double* act,
                           int64_t act_stride, const double* road_q, const double* a,
                           float* obs, uint8_t* terminated, uint8_t* truncated) {
  const int64_t ns = c->ns, ny = c->ny, dim = c->obs_dim, nflt = c->nflt, npv = c->npv;
  const int64_t hp1 = c->horizon + 1;
  int64_t nonfinite = 0;
  for (int64_t r = 0; r < c->n; r++) {
    double* S = c->S + r * ns;
    double* Y = c->Y + r * ny;
    const double* qp = qpos + r * qpos_stride;
    const double* qv = qvel + r * qvel_stride;
    for (int i = 0; i < NQ; i++) {
      S[c->s_qvp + i] = S[c->s_qv + i];
      S[c->s_qp + i] = qp[i];
      S[c->s_qv + i] = qv[i];
    }
    for (int i = 0; i < NCORNER; i++) S[c->s_rd + i] = road_q[NCORNER * r + i];
    const double* wka = act + r * act_stride + c->a_wk;
    for (int i = 0; i < NWK; i++) S[c->s_wka + i] = wka[i];
    const int64_t kn = c->k[r] < c->horizon ? c->k[r] + 1 : c->horizon;
    if (npv) {
      const double* pv = c->preview + (r * hp1 + kn) * npv;
      for (int64_t i = 0; i < npv; i++) S[c->s_pv + i] = pv[i];
    }
    if (c->npvt) {
      const double* pv = c->preview_true + (r * hp1 + kn) * c->npvt;
      for (int64_t i = 0; i < c->npvt; i++) S[c->s_pvt + i] = pv[i];
    }
    if (c->nlag) {
      const double* u = act + r * act_stride + c->a_lag;
      for (int64_t i = 0; i < c->nlag; i++) S[c->s_lag + i] = u[i];
    }
    if (c->npend) { /* after step k the slot of step k + 1 + j applies j steps from now */
      const double* q = c->fifo + r * c->delay * NCORNER;
      for (int64_t j = 0; j < c->delay; j++) {
        const double* slot = q + ((c->k[r] + 1 + j) % c->delay) * NCORNER;
        for (int i = 0; i < NCORNER; i++) S[c->s_pend + NCORNER * j + i] = slot[i];
      }
    }
    /* Y = S M */
    for (int64_t j = 0; j < ny; j++) {
      double acc = 0.0;
      for (int64_t p = c->m_ptr[j]; p < c->m_ptr[j + 1]; p++) acc += S[c->m_row[p]] * c->m_val[p];
      Y[j] = acc;
    }
    for (int64_t i = 0; i < nflt; i++) S[c->s_flt + i] = Y[c->y_flt + i];
    double finite_sum = 0.0;
    for (int64_t i = 0; i < ns; i++) finite_sum += S[i];
    if (!isfinite(finite_sum)) nonfinite++;
    /* reward terms */
    double* t = c->terms + r * NTERM;
    const double* qs = c->quad_scale + r * NQUAD;
    double t3[3] = {0.0, 0.0, 0.0};
    for (int i = 0; i < NQUAD; i++) {
      const double q = Y[c->y_quad + i];
      const double qq = q * q * qs[i];
      for (int o = 0; o < 3; o++) t3[o] += qq * c->W[3 * i + o];
    }
    t[0] = t3[0];
    t[1] = t3[1];
    t[2] = t3[2];
    if (!c->semi && a) {
      const double* ar = a + NCORNER * r;
      double e = 0.0;
      for (int i = 0; i < NCORNER; i++) e += ar[i] * ar[i];
      t[3] = e * c->energy_w;
    }
    const double* thr = c->check_thr + r * NCHECK;
    uint8_t term = 0;
    for (int i = 0; i < NCHECK; i++) {
      if (Y[c->y_check + i] >= thr[i]) term = 1;
    }
    t[4] = term ? c->penalty : 0.0 * c->penalty;
    c->reward[r] = (((t[0] + t[1]) + t[2]) + t[3]) + t[4];
    c->k[r] += 1;
    terminated[r] = term;
    truncated[r] = (uint8_t)(!term && c->k[r] >= c->end_k[r]);
    float* o = obs + r * dim;
    const double* nz = c->noise ? c->noise + (r * hp1 + kn) * NSENSOR : NULL;
    for (int64_t i = 0; i < dim; i++) {
      double v = Y[i];
      if (nz && i < NSENSOR) v += nz[i];
      v = v > c->obs_lo[i] ? v : c->obs_lo[i];
      v = v < c->obs_hi[i] ? v : c->obs_hi[i];
      o[i] = (float)v;
    }
  }
  return nonfinite;
}

/* The MuJoCo header version this file was compiled against (checked at load time). */
int busuq_mujoco_header_version(void) { return mjVERSION_HEADER; }

/* A minimal Python module so that the shared library is importable and locatable. */
static struct PyModuleDef busuq_episode_module = {
    PyModuleDef_HEAD_INIT, "_episode",
    "Native per-step episode arithmetic; load with ctypes (busuq.envs.episode_native).", -1,
    NULL,
};

PyMODINIT_FUNC PyInit__episode(void) { return PyModule_Create(&busuq_episode_module); }
