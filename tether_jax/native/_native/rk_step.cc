// One explicit Runge-Kutta step of the tether's displacement-form vector field,
// as an XLA FFI handler (tether_jax.native builds and registers it).
//
// The arithmetic is that of tether_jax.dynamics.displacement_accelerations on
// the simulator's flat component-major state
//     y = [dx_x, dx_y, dx_z, v_x, v_y, v_z]   (each a row of N nodes),
// and that of tether_jax.solvers._UnrolledERK.step for the stages: every
// stage state is y0 + sum_l a_il k_l with k_l = h f(stage l). Written by hand
// because XLA's CPU backend splits this step into about 190 kernels (docs/simulation.md).
//
// With tides (attribute n_bodies = B > 0, tether_jax.tides), the state has one more entry, the
// tides' work (J), after the 6 rows: y = [..., W], with W' = sum_i m_i a_tide(r_i) . v_i (as
// tether_jax.dynamics.tidal_power), and each node feels the third-body tide of
// tether_jax.forces.third_body_tide (Battin's form) from the B bodies at the stage's positions.
//
// Inputs (float64): y0 (6N [+1]), f0 (same, f(y0) when `have_f0` is 1), h (), have_f0 (),
//   rref (3N), dref (3N) (reference positions and spring vectors, component-major),
//   stiffness, rest, damping, inv_masses (N each; 1 / node mass), mu (), omega (),
//   j2 (), radius () (the J2 term of tether_jax.forces.gravity; j2 = 0: point mass, and the
//   J2 arithmetic is skipped), bodies (s x B x 3: each stage's body positions in the rotating frame;
//   any 3 s entries when B = 0), mu_bodies (B; any 1 entry when B = 0),
//   a (s x s, row i = stage i's coefficients), b_sol (s), b_err (s).
// Attributes: ssal (int64; 1 = y1 is the last stage's state), n_bodies (int64, B).
// Outputs: y1 (6N), y_err (6N), ks (s x 6N; ks[i] = h f(stage i)), f_last (6N, f of the last
//   stage), finite (() 1.0 if every entry of y1 is finite, else 0.0).
#include <algorithm>
#include <cmath>
#include <cstddef>
#include <cstdint>
#include <limits>
#include <vector>


#include "xla/ffi/api/ffi.h"

namespace ffi = xla::ffi;

namespace {

constexpr std::size_t kMaxBodies = 4;

struct Tether {
  std::size_t n;
  const double *rref, *dref, *k, *rest, *c, *inv_m;
  double mu, w, j2, radius;
  std::size_t nb;          // tidal bodies (0: no tides)
  const double* bodies;    // this stage's body positions (nb x 3)
  const double* mu_b;      // their gravitational parameters (nb)
};

// Tidal accelerations ts (3N) at state y: the sum over the bodies of
// -(mu_b / |r_b - r|^3) (r + f(q) r_b), q = r.(r - 2 r_b) / |r_b|^2, f(q) = (1 + q)^(3/2) - 1 in
// Battin's form q (3 + 3q + q^2) / (1 + (1 + q)^(3/2)) (tether_jax.forces.third_body_tide).
// A loop of its own, bodies outside, so that the node loop vectorises.
void tides(const Tether& p, const double* __restrict y, double* __restrict ts) {
  const std::size_t n = p.n;
  const double *dx = y, *dy = y + n, *dz = y + 2 * n;
  const double *rref = p.rref;
  double *tx = ts, *ty = ts + n, *tz = ts + 2 * n;
  for (std::size_t i = 0; i < 3 * n; ++i) ts[i] = 0.0;
  for (std::size_t b = 0; b < p.nb; ++b) {
    const double bx = p.bodies[3 * b], by = p.bodies[3 * b + 1], bz = p.bodies[3 * b + 2];
    const double b2 = bx * bx + by * by + bz * bz;
    const double b3 = std::pow(b2, 1.5), mu = p.mu_b[b];
#pragma GCC ivdep
    for (std::size_t i = 0; i < n; ++i) {
      const double rx = rref[i] + dx[i], ry = rref[n + i] + dy[i], rz = rref[2 * n + i] + dz[i];
      const double q = (rx * (rx - 2.0 * bx) + ry * (ry - 2.0 * by) + rz * (rz - 2.0 * bz)) / b2;
      const double s = (1.0 + q) * std::sqrt(1.0 + q);
      const double f = q * (3.0 + 3.0 * q + q * q) / (1.0 + s);
      const double a = -(mu * (1.0 / (b3 * s)));
      tx[i] += a * (rx + f * bx);
      ty[i] += a * (ry + f * by);
      tz[i] += a * (rz + f * bz);
    }
  }
}

// The tides' power sum_i m_i a_tide_i . v_i (W), from ts.
double tidal_power(const Tether& p, const double* __restrict y, const double* __restrict ts) {
  const std::size_t n = p.n;
  const double *vx = y + 3 * n, *vy = y + 4 * n, *vz = y + 5 * n;
  double power = 0.0;
  for (std::size_t i = 0; i < n; ++i)
    power += (ts[i] * vx[i] + ts[n + i] * vy[i] + ts[2 * n + i] * vz[i]) / p.inv_m[i];
  return power;
}

// Spring forces fs (3N) of the springs j in [j0, j1) at state y.
void springs(const Tether& p, const double* __restrict y, double* __restrict fs, std::size_t j0,
             std::size_t j1) {
  const std::size_t n = p.n;
  const double *dx = y, *dy = y + n, *dz = y + 2 * n;
  const double *vx = y + 3 * n, *vy = y + 4 * n, *vz = y + 5 * n;
  const double *dref = p.dref, *k = p.k, *rest = p.rest, *c = p.c;
  double *fx = fs, *fy = fs + n, *fz = fs + 2 * n;
  // Spring j joins node j-1 and j (node -1: the anchor, at rest, zero displacement).
  auto spring = [&](std::size_t j, double px, double py, double pz, double qx, double qy, double qz) {
    const double ax = dref[j] + (dx[j] - px), ay = dref[n + j] + (dy[j] - py),
                 az = dref[2 * n + j] + (dz[j] - pz);
    const double bx = vx[j] - qx, by = vy[j] - qy, bz = vz[j] - qz;
    const double sq = ax * ax + ay * ay + az * az;
    const double len = sq > 0 ? std::sqrt(sq > 0 ? sq : 1.0) : 0.0;
    const double inv = 1.0 / (len > 0 ? len : 1.0);
    const double stretch = len - rest[j];
    const double tension = k[j] * (stretch > 0 ? stretch : 0.0);
    const double rate = (bx * ax + by * ay + bz * az) * inv;
    const double mag = len >= rest[j] ? tension + c[j] * rate : 0.0;  // tension only
    const double s = mag * inv;
    fx[j] = s * ax;
    fy[j] = s * ay;
    fz[j] = s * az;
  };
  if (j0 == 0 && j1 > 0) {
    spring(0, 0, 0, 0, 0, 0, 0);
    j0 = 1;
  }
#pragma GCC ivdep
  for (std::size_t j = j0; j < j1; ++j) spring(j, dx[j - 1], dy[j - 1], dz[j - 1], vx[j - 1], vy[j - 1], vz[j - 1]);
}

// out = scale * f(y) at the nodes i in [i0, i1), from the spring forces fs (and the tidal
// accelerations ts). J2, TIDES: with the oblateness term and the tides (template flags, so the
// point-mass loop carries no extra arithmetic).
// Gravity per unit mass at r is (g x, g y, g3 z) (tether_jax.forces.gravity): point mass, and with J2
// g = -(mu / r^3) [x f1, y f1, z f3], k = 1.5 J2 (R / r)^2 (c2 = 1.5 J2 R^2).
template <bool J2>
inline void gravity_factors(double mu, double c2, double rx, double ry, double rz, double& g, double& g3) {
  const double sq = rx * rx + ry * ry + rz * rz;
  const double rn = sq > 0 ? std::sqrt(sq > 0 ? sq : 1.0) : 0.0;
  g = -mu / (rn * rn * rn);
  g3 = g;
  if constexpr (J2) {
    const double inv_sq = 1.0 / (sq > 0 ? sq : 1.0);
    const double kk = c2 * inv_sq;
    const double z2 = rz * rz * inv_sq;
    g3 = g * (1.0 + kk * (3.0 - 5.0 * z2));
    g = g * (1.0 + kk * (1.0 - 5.0 * z2));
  }
}

template <bool J2, bool TIDES>
void nodes_impl(const Tether& p, const double* __restrict y, const double* __restrict fs,
                const double* __restrict ts, double scale, double* __restrict out, std::size_t i0,
                std::size_t i1) {
  const std::size_t n = p.n;
  const double *dx = y, *dy = y + n, *dz = y + 2 * n;
  const double *vx = y + 3 * n, *vy = y + 4 * n, *vz = y + 5 * n;
  const double *rref = p.rref, *inv_m = p.inv_m;
  const double *fx = fs, *fy = fs + n, *fz = fs + 2 * n;
  double *ox = out, *oy = out + n, *oz = out + 2 * n;
  double *gx_ = out + 3 * n, *gy_ = out + 4 * n, *gz_ = out + 5 * n;
  const double mu = p.mu, w = p.w;
  const double c2 = 1.5 * p.j2 * (p.radius * p.radius);
  // Node i: springs i and i+1 (none above the counterweight), gravity, frame terms.
  auto node = [&](std::size_t i, double ux, double uy, double uz) {
    const double nx = ux - fx[i], ny = uy - fy[i], nz = uz - fz[i];
    const double rx = rref[i] + dx[i], ry = rref[n + i] + dy[i], rz = rref[2 * n + i] + dz[i];
    double g, g3;
    gravity_factors<J2>(mu, c2, rx, ry, rz, g, g3);
    // F / m = net / m + gravity, with 1/m given (multiplications, not three divides).
    const double im = inv_m[i];
    ox[i] = scale * vx[i];
    oy[i] = scale * vy[i];
    oz[i] = scale * vz[i];
    if constexpr (TIDES) {
      gx_[i] = scale * ((nx * im + g * rx) + ((w * w * rx + 2 * w * vy[i]) + ts[i]));
      gy_[i] = scale * ((ny * im + g * ry) + ((w * w * ry - 2 * w * vx[i]) + ts[n + i]));
      gz_[i] = scale * ((nz * im + g3 * rz) + ts[2 * n + i]);
    } else {
      gx_[i] = scale * ((nx * im + g * rx) + (w * w * rx + 2 * w * vy[i]));
      gy_[i] = scale * ((ny * im + g * ry) + (w * w * ry - 2 * w * vx[i]));
      gz_[i] = scale * (nz * im + g3 * rz);
    }
  };
  const std::size_t last = i1 == n ? n - 1 : i1;
#pragma GCC ivdep
  for (std::size_t i = i0; i < last; ++i) node(i, fx[i + 1], fy[i + 1], fz[i + 1]);
  if (i1 == n && i0 < n) node(n - 1, 0, 0, 0);
}

// The node loop for this problem's terms.
void nodes(const Tether& p, const double* __restrict y, const double* __restrict fs,
           const double* __restrict ts, double scale, double* __restrict out, std::size_t i0, std::size_t i1) {
  const bool j2 = p.j2 != 0.0, tide = p.nb > 0;
  if (tide) {
    if (j2)
      nodes_impl<true, true>(p, y, fs, ts, scale, out, i0, i1);
    else
      nodes_impl<false, true>(p, y, fs, ts, scale, out, i0, i1);
  } else if (j2) {
    nodes_impl<true, false>(p, y, fs, ts, scale, out, i0, i1);
  } else {
    nodes_impl<false, false>(p, y, fs, ts, scale, out, i0, i1);
  }
}

// out = base + sum_l co[l] ks[l] over the nonzero co (base may be null: 0), four terms per pass,
// on the entries [q0, q1).
void combination_range(std::size_t len, const double* base, const double* ks, const double* co, int count,
                       double* out, std::size_t q0, std::size_t q1) {
  const double* kp[64];
  double cf[64];
  int nnz = 0;
  for (int l = 0; l < count && nnz < 64; ++l)
    if (co[l] != 0.0) {
      kp[nnz] = ks + static_cast<std::size_t>(l) * len;
      cf[nnz] = co[l];
      ++nnz;
    }
  if (nnz == 0) {
    for (std::size_t q = q0; q < q1; ++q) out[q] = base ? base[q] : 0.0;
    return;
  }
  bool first = true;
  for (int j = 0; j < nnz; j += 4) {
    const int r = nnz - j < 4 ? nnz - j : 4;
    const double a0 = cf[j], a1 = r > 1 ? cf[j + 1] : 0.0, a2 = r > 2 ? cf[j + 2] : 0.0,
                 a3 = r > 3 ? cf[j + 3] : 0.0;
    const double* __restrict k0 = kp[j];
    const double* __restrict k1 = r > 1 ? kp[j + 1] : k0;
    const double* __restrict k2 = r > 2 ? kp[j + 2] : k0;
    const double* __restrict k3 = r > 3 ? kp[j + 3] : k0;
    const double* b = first ? base : out;
    if (b == nullptr) {
      for (std::size_t q = q0; q < q1; ++q) out[q] = a0 * k0[q] + a1 * k1[q] + a2 * k2[q] + a3 * k3[q];
    } else {
      for (std::size_t q = q0; q < q1; ++q) out[q] = b[q] + (a0 * k0[q] + a1 * k1[q] + a2 * k2[q] + a3 * k3[q]);
    }
    first = false;
  }
}

// out = base + sum_l co[l] ks[l] on all len entries.
void combination(std::size_t len, const double* base, const double* ks, const double* co, int count,
                 double* out) {
  combination_range(len, base, ks, co, count, out, 0, len);
}

// out = scale * f(y) at RK stage `stage` (its body positions); fs and ts are 3N scratch.
void field(const Tether& p, std::size_t stage, const double* __restrict y, double scale, double* __restrict out,
           double* __restrict fs, double* __restrict ts) {
  Tether q = p;
  q.bodies = p.bodies + stage * 3 * p.nb;
  springs(q, y, fs, 0, q.n);
  if (q.nb > 0) tides(q, y, ts);
  nodes(q, y, fs, ts, scale, out, 0, q.n);
  if (q.nb > 0) out[6 * q.n] = scale * tidal_power(q, y, ts);
}

// ---------------------------------------------------------------- the climbing elevators
// The climb's state (tether_jax.climb_dynamics.ClimbState, packed component-major) is the tether's
// 6 rows of N, then the K climbers' rows px, py, pz, vx, vy, vz, I (the PI integral), W (the drive's
// work), then the damping's work: 6N + 8K + 1 entries. The arithmetic below is that of
// tether_jax.climb_dynamics.climb_terms and _loads, line for line (tests/test_native.py holds the two
// equal stage by stage); with tides the climb uses the pure-JAX solvers.
struct Climbers {
  std::size_t k;
  // (9, K) rows: mass, direction, start time, T_a, T_c, T_d, v_c, K_P, K_I.
  const double *mass, *dir, *start, *ta, *tc, *td, *vc, *kp, *ki;
  double r_min, reaction, feed_forward, tau;
  bool friction;
  const double* tan;     // (3, N-1) the node tangents of the contact search, component-major
  const double* anchor;  // (3)
  const double* times;   // (s) the stage times t0 + c_i h
};

// V(t) of climber e (tether_jax.control.SpeedProfile.speed).
double profile_speed(const Climbers& c, std::size_t e, double t) {
  const double tau = t - c.start[e], ta = c.ta[e], tc = c.tc[e], td = c.td[e], vc = c.vc[e];
  const double tac = ta + tc;
  if (tau <= 0 || tau >= tac + td) return 0.0;
  if (tau < ta) return 0.5 * vc * (1.0 - std::cos(M_PI * tau / ta));
  if (tau <= tac) return vc;
  return 0.5 * vc * (1.0 - std::cos(M_PI * (tau - tac + td) / td));
}

struct Vec3 {
  double x, y, z;
};
inline Vec3 operator+(Vec3 a, Vec3 b) { return {a.x + b.x, a.y + b.y, a.z + b.z}; }
inline Vec3 operator-(Vec3 a, Vec3 b) { return {a.x - b.x, a.y - b.y, a.z - b.z}; }
inline Vec3 operator*(double s, Vec3 a) { return {s * a.x, s * a.y, s * a.z}; }
inline double dot(Vec3 a, Vec3 b) { return a.x * b.x + a.y * b.y + a.z * b.z; }
inline double norm(Vec3 a) {  // tether_jax.forces.safe_norm
  const double sq = dot(a, a);
  return sq > 0 ? std::sqrt(sq) : 0.0;
}

// out (= scale * the free tether's f(y), from field()) becomes scale * the climb's f(y).
void climb_terms(const Tether& p, const Climbers& c, double t, const double* __restrict y,
                 const double* __restrict fs, double scale, double* __restrict out) {
  const std::size_t n = p.n, K = c.k, base = 6 * n;
  const double *dx = y, *dy = y + n, *dz = y + 2 * n;
  const double *vx = y + 3 * n, *vy = y + 4 * n, *vz = y + 5 * n;
  const double *rref = p.rref, *inv_m = p.inv_m, w = p.w;
  const double c2 = 1.5 * p.j2 * (p.radius * p.radius);
  auto r_at = [&](std::size_t i) { return Vec3{rref[i] + dx[i], rref[n + i] + dy[i], rref[2 * n + i] + dz[i]}; };
  auto v_at = [&](std::size_t i) { return Vec3{vx[i], vy[i], vz[i]}; };
  auto frame = [&](Vec3 r, Vec3 v) { return Vec3{w * w * r.x + 2 * w * v.y, w * w * r.y - 2 * w * v.x, 0.0}; };
  auto gravity = [&](Vec3 r) {
    double g, g3;
    if (p.j2 != 0.0)
      gravity_factors<true>(p.mu, c2, r.x, r.y, r.z, g, g3);
    else
      gravity_factors<false>(p.mu, c2, r.x, r.y, r.z, g, g3);
    return Vec3{g * r.x, g * r.y, g3 * r.z};
  };
  // The tether's accelerations (f/m + frame) at node i, before the climbers' loads.
  auto acc_at = [&](std::size_t i) {
    return (1.0 / scale) * Vec3{out[3 * n + i], out[4 * n + i], out[5 * n + i]};
  };
  thread_local std::vector<double> load;  // per climber: node a, node b, d_a (3), d_b (3)
  load.resize(8 * K);
  for (std::size_t e = 0; e < K; ++e) {
    const Vec3 re{y[base + e], y[base + K + e], y[base + 2 * K + e]};
    const Vec3 ve{y[base + 3 * K + e], y[base + 4 * K + e], y[base + 5 * K + e]};
    const double integral = y[base + 6 * K + e], m = c.mass[e];
    // Contact search (tether_jax.elevator.contact_spring): the nodes passed.
    std::size_t k = 0;
    for (std::size_t i = 0; i + 1 < n; ++i) {
      const Vec3 rel = re - r_at(i);
      k += (rel.x * c.tan[i] + rel.y * c.tan[(n - 1) + i] + rel.z * c.tan[2 * (n - 1) + i]) > 0;
    }
    const bool has_a = k > 0;
    const std::size_t ka = has_a ? k - 1 : 0;
    const Vec3 ra = has_a ? r_at(ka) : Vec3{c.anchor[0], c.anchor[1], c.anchor[2]};
    const Vec3 va = has_a ? v_at(ka) : Vec3{0.0, 0.0, 0.0};
    const Vec3 rb = r_at(k), vb = v_at(k);
    const double stiffness = p.k[k], rest = p.rest[k], damping = p.c[k];
    const Vec3 chord_v = rb - ra;
    const double chord = norm(chord_v);
    const Vec3 tan = (1.0 / chord) * chord_v;
    const double xi = std::min(std::max(dot(re - ra, tan) / chord, 0.0), 1.0);
    const Vec3 v_contact = (1.0 - xi) * va + xi * vb;
    const double rel_speed = dot(ve - v_contact, tan);
    const double target = c.dir[e] * profile_speed(c, e, t);
    const double end = c.start[e] + c.ta[e] + c.tc[e] + c.td[e];
    const bool moving = (t > c.start[e]) && (t < end);
    const Vec3 static_e = gravity(re) + Vec3{w * w * re.x, w * w * re.y, 0.0};
    const double feed = -c.feed_forward * m * dot(static_e, tan);
    double drive = feed + c.kp[e] * (target - rel_speed) + c.ki[e] * integral;  // (38)
    double d_integral = target - rel_speed;
    double weight = c.reaction;
    const Vec3 f_k{fs[k], fs[n + k], fs[2 * n + k]};
    const double rate = dot(vb - va, tan);
    // tether_jax.elevator.coupling_forces without the drive: series spring (14), normal force (20).
    const Vec3 q1 = re - ra, q2 = rb - re;
    const double stretch = norm(q1) + norm(q2) - rest;
    const double tension = stiffness * (stretch > 0 ? stretch : 0.0);
    const Vec3 kink = (1.0 / std::max(norm(q2), c.r_min)) * q2 - (1.0 / std::max(norm(q1), c.r_min)) * q1;
    const Vec3 normal = tension * (kink - dot(kink, tan) * tan);
    const Vec3 damp = (stretch >= 0 ? damping * rate : 0.0) * tan;
    const Vec3 da0 = (tension * tan - (1.0 - xi) * normal) + damp - f_k;
    const Vec3 db0 = ((-tension) * tan - xi * normal) - damp + f_k;
    const Vec3 free_e = ((1.0 / m) * normal + gravity(re)) + frame(re, ve);
    if (c.friction) {
      const Vec3 acc_a = acc_at(ka) + inv_m[ka] * da0;
      const Vec3 acc_b = acc_at(k) + inv_m[k] * db0;
      const double acc_rel = dot((free_e - (1.0 - xi) * (has_a ? acc_a : Vec3{0.0, 0.0, 0.0})) - xi * acc_b, tan);
      const double inv_mass =
          (1.0 / m + (has_a ? (1.0 - xi) * (1.0 - xi) * inv_m[ka] : 0.0)) + xi * xi * inv_m[k];
      const double hold = (-rel_speed / c.tau - acc_rel) / inv_mass;
      drive = moving ? drive : hold;
      d_integral = moving ? d_integral : 0.0;
      weight = moving ? weight : 1.0;
    }
    const Vec3 push = drive * tan;
    const Vec3 da = da0 - ((1.0 - xi) * weight) * push;
    const Vec3 db = db0 - (xi * weight) * push;
    const Vec3 acc_e = free_e + (1.0 / m) * push;
    const double power = drive * (dot(ve, tan) - weight * dot(v_contact, tan));
    double* L = load.data() + 8 * e;
    L[0] = has_a ? static_cast<double>(ka) : -1.0;
    L[1] = static_cast<double>(k);
    L[2] = da.x, L[3] = da.y, L[4] = da.z, L[5] = db.x, L[6] = db.y, L[7] = db.z;
    out[base + e] = scale * ve.x;
    out[base + K + e] = scale * ve.y;
    out[base + 2 * K + e] = scale * ve.z;
    out[base + 3 * K + e] = scale * acc_e.x;
    out[base + 4 * K + e] = scale * acc_e.y;
    out[base + 5 * K + e] = scale * acc_e.z;
    out[base + 6 * K + e] = scale * d_integral;
    out[base + 7 * K + e] = scale * power;
  }
  // The loads on the tether's nodes, after every climber has read the free tether's accelerations.
  for (std::size_t e = 0; e < K; ++e) {
    const double* L = load.data() + 8 * e;
    for (int side = 0; side < 2; ++side) {
      if (L[side] < 0) continue;  // the anchor's share
      const std::size_t i = static_cast<std::size_t>(L[side]);
      for (int comp = 0; comp < 3; ++comp) out[(3 + comp) * n + i] += scale * L[2 + 3 * side + comp] * inv_m[i];
    }
  }
  // The damping's power, -sum_j C_j rate_j^2 over the taut springs (tether_jax.climb_dynamics._loads).
  double power = 0.0;
  for (std::size_t j = 0; j < n; ++j) {
    if (p.c[j] == 0.0) continue;
    const Vec3 below = j > 0 ? Vec3{dx[j - 1], dy[j - 1], dz[j - 1]} : Vec3{0.0, 0.0, 0.0};
    const Vec3 vbelow = j > 0 ? v_at(j - 1) : Vec3{0.0, 0.0, 0.0};
    const Vec3 d = Vec3{p.dref[j], p.dref[n + j], p.dref[2 * n + j]} + (Vec3{dx[j], dy[j], dz[j]} - below);
    const double length = norm(d);
    const double rate = dot(v_at(j) - vbelow, d) / (length > 0 ? length : 1.0);
    if (length >= p.rest[j]) power -= p.c[j] * rate * rate;
  }
  out[base + 8 * K] = scale * power;
}

// One explicit RK step of ``field(stage, y, scale, out)`` (out = scale * f(y) at stage `stage`):
// every stage state is y0 + sum_l a_il k_l with k_l = h f(stage l), as tether_jax.solvers.rk_stages.
// Writes y1, y_err, ks (s x len), f_last (f of the last stage) and finite (1.0 if y1 is finite).
template <class Field>
void rk_loop(std::size_t len, std::size_t s, double h, bool have, bool ssal, const double* A,
             const double* b_sol, const double* b_err, const double* Y0, const double* F0, double* Y1,
             double* y_err, double* K, double* fl, double* finite, Field field) {
  thread_local std::vector<double> stage;
  stage.resize(len);
  double* ST = stage.data();
  if (have) {
    for (std::size_t q = 0; q < len; ++q) K[q] = h * F0[q];
  } else {
    field(0, Y0, h, K);
  }
  for (std::size_t i = 1; i < s; ++i) {
    double* yi = (ssal && i + 1 == s) ? Y1 : ST;
    combination(len, Y0, K, A + i * s, static_cast<int>(i), yi);
    field(i, yi, h, K + i * len);
  }
  if (!ssal) combination(len, Y0, K, b_sol, static_cast<int>(s), Y1);
  if (s == 1 && ssal)
    for (std::size_t q = 0; q < len; ++q) Y1[q] = Y0[q];
  combination(len, nullptr, K, b_err, static_cast<int>(s), y_err);
  // f of the last stage (the next step's first, FSAL): ks[s-1] / h; and whether y1 is finite
  // (an integer OR, which vectorises; a floating-point sum would not, under IEEE rules).
  const double inv_h = 1.0 / h;
  const double* klast = K + (s - 1) * len;
  int bad = 0;
  for (std::size_t q = 0; q < len; ++q) {
    fl[q] = klast[q] * inv_h;
    bad |= !(std::fabs(Y1[q]) <= std::numeric_limits<double>::max());
  }
  finite[0] = bad ? 0.0 : 1.0;
}

ffi::Error RkStepImpl(ffi::Buffer<ffi::F64> y0, ffi::Buffer<ffi::F64> f0, ffi::Buffer<ffi::F64> h_buf,
                      ffi::Buffer<ffi::F64> have_f0, ffi::Buffer<ffi::F64> rref, ffi::Buffer<ffi::F64> dref,
                      ffi::Buffer<ffi::F64> stiffness, ffi::Buffer<ffi::F64> rest, ffi::Buffer<ffi::F64> damping,
                      ffi::Buffer<ffi::F64> inv_masses, ffi::Buffer<ffi::F64> mu, ffi::Buffer<ffi::F64> omega,
                      ffi::Buffer<ffi::F64> j2, ffi::Buffer<ffi::F64> radius, ffi::Buffer<ffi::F64> bodies,
                      ffi::Buffer<ffi::F64> mu_bodies, ffi::Buffer<ffi::F64> a,
                      ffi::Buffer<ffi::F64> b_sol, ffi::Buffer<ffi::F64> b_err,
                      int64_t ssal, int64_t n_bodies, ffi::ResultBuffer<ffi::F64> y1,
                      ffi::ResultBuffer<ffi::F64> y_err, ffi::ResultBuffer<ffi::F64> ks,
                      ffi::ResultBuffer<ffi::F64> f_last, ffi::ResultBuffer<ffi::F64> finite) {
  const std::size_t n = inv_masses.element_count();
  const std::size_t len = y0.element_count();
  const std::size_t s = b_sol.element_count();
  const std::size_t nb = n_bodies > 0 ? static_cast<std::size_t>(n_bodies) : 0;
  if (len != 6 * n + (nb > 0 ? 1 : 0) || nb > kMaxBodies ||
      bodies.element_count() != s * 3 * (nb > 0 ? nb : 1) || mu_bodies.element_count() != (nb > 0 ? nb : 1) ||
      f0.element_count() != len || rref.element_count() != 3 * n ||
      dref.element_count() != 3 * n || stiffness.element_count() != n || rest.element_count() != n ||
      damping.element_count() != n || a.element_count() != s * s || b_err.element_count() != s ||
      ks->element_count() != s * len || s < 1 || n < 1)
    return ffi::Error(ffi::ErrorCode::kInvalidArgument, "tether_rk_step: inconsistent buffer sizes");
  const Tether p{n, rref.typed_data(), dref.typed_data(), stiffness.typed_data(), rest.typed_data(),
                 damping.typed_data(), inv_masses.typed_data(), mu.typed_data()[0], omega.typed_data()[0],
                 j2.typed_data()[0], radius.typed_data()[0], nb, bodies.typed_data(), mu_bodies.typed_data()};
  thread_local std::vector<double> fs, ts;
  fs.resize(3 * n);
  ts.resize(nb > 0 ? 3 * n : 1);
  double* FS = fs.data();
  double* TS = ts.data();
  rk_loop(len, s, h_buf.typed_data()[0], have_f0.typed_data()[0] != 0.0, ssal != 0, a.typed_data(),
          b_sol.typed_data(), b_err.typed_data(), y0.typed_data(), f0.typed_data(), y1->typed_data(),
          y_err->typed_data(), ks->typed_data(), f_last->typed_data(), finite->typed_data(),
          [&](std::size_t stage, const double* y, double scale, double* out) {
            field(p, stage, y, scale, out, FS, TS);
          });
  return ffi::Error::Success();
}

// The climb's step: as RkStepImpl (no tides), with the climbers' inputs.
ffi::Error ClimbStepImpl(ffi::Buffer<ffi::F64> y0, ffi::Buffer<ffi::F64> f0, ffi::Buffer<ffi::F64> h_buf,
                         ffi::Buffer<ffi::F64> have_f0, ffi::Buffer<ffi::F64> rref, ffi::Buffer<ffi::F64> dref,
                         ffi::Buffer<ffi::F64> stiffness, ffi::Buffer<ffi::F64> rest,
                         ffi::Buffer<ffi::F64> damping, ffi::Buffer<ffi::F64> inv_masses, ffi::Buffer<ffi::F64> mu,
                         ffi::Buffer<ffi::F64> omega, ffi::Buffer<ffi::F64> j2, ffi::Buffer<ffi::F64> radius,
                         ffi::Buffer<ffi::F64> times, ffi::Buffer<ffi::F64> climbers,
                         ffi::Buffer<ffi::F64> coupling, ffi::Buffer<ffi::F64> tangents,
                         ffi::Buffer<ffi::F64> anchor, ffi::Buffer<ffi::F64> a, ffi::Buffer<ffi::F64> b_sol,
                         ffi::Buffer<ffi::F64> b_err, int64_t ssal, int64_t friction,
                         ffi::ResultBuffer<ffi::F64> y1, ffi::ResultBuffer<ffi::F64> y_err,
                         ffi::ResultBuffer<ffi::F64> ks, ffi::ResultBuffer<ffi::F64> f_last,
                         ffi::ResultBuffer<ffi::F64> finite) {
  const std::size_t n = inv_masses.element_count();
  const std::size_t len = y0.element_count();
  const std::size_t s = b_sol.element_count();
  const std::size_t K = climbers.element_count() / 9;
  if (K < 1 || climbers.element_count() != 9 * K || len != 6 * n + 8 * K + 1 || f0.element_count() != len ||
      rref.element_count() != 3 * n || dref.element_count() != 3 * n || stiffness.element_count() != n ||
      rest.element_count() != n || damping.element_count() != n || times.element_count() != s ||
      coupling.element_count() != 4 || tangents.element_count() != 3 * (n - 1) || anchor.element_count() != 3 ||
      a.element_count() != s * s || b_err.element_count() != s || ks->element_count() != s * len || s < 1 ||
      n < 2)
    return ffi::Error(ffi::ErrorCode::kInvalidArgument, "tether_climb_step: inconsistent buffer sizes");
  const Tether p{n, rref.typed_data(), dref.typed_data(), stiffness.typed_data(), rest.typed_data(),
                 damping.typed_data(), inv_masses.typed_data(), mu.typed_data()[0], omega.typed_data()[0],
                 j2.typed_data()[0], radius.typed_data()[0], 0, nullptr, nullptr};
  const double* cl = climbers.typed_data();
  const double* cp = coupling.typed_data();
  const Climbers c{K, cl, cl + K, cl + 2 * K, cl + 3 * K, cl + 4 * K, cl + 5 * K, cl + 6 * K, cl + 7 * K,
                   cl + 8 * K, cp[0], cp[1], cp[2], cp[3], friction != 0, tangents.typed_data(),
                   anchor.typed_data(), times.typed_data()};
  thread_local std::vector<double> fs;
  fs.resize(3 * n);
  double* FS = fs.data();
  rk_loop(len, s, h_buf.typed_data()[0], have_f0.typed_data()[0] != 0.0, ssal != 0, a.typed_data(),
          b_sol.typed_data(), b_err.typed_data(), y0.typed_data(), f0.typed_data(), y1->typed_data(),
          y_err->typed_data(), ks->typed_data(), f_last->typed_data(), finite->typed_data(),
          [&](std::size_t stage, const double* y, double scale, double* out) {
            springs(p, y, FS, 0, n);
            nodes(p, y, FS, nullptr, scale, out, 0, n);
            climb_terms(p, c, c.times[stage], y, FS, scale, out);
          });
  return ffi::Error::Success();
}

}  // namespace

XLA_FFI_DEFINE_HANDLER_SYMBOL(TetherClimbStep, ClimbStepImpl,
                              ffi::Ffi::Bind()
                                  .Arg<ffi::Buffer<ffi::F64>>()  // y0
                                  .Arg<ffi::Buffer<ffi::F64>>()  // f0
                                  .Arg<ffi::Buffer<ffi::F64>>()  // h
                                  .Arg<ffi::Buffer<ffi::F64>>()  // have_f0
                                  .Arg<ffi::Buffer<ffi::F64>>()  // rref
                                  .Arg<ffi::Buffer<ffi::F64>>()  // dref
                                  .Arg<ffi::Buffer<ffi::F64>>()  // stiffness
                                  .Arg<ffi::Buffer<ffi::F64>>()  // rest
                                  .Arg<ffi::Buffer<ffi::F64>>()  // damping
                                  .Arg<ffi::Buffer<ffi::F64>>()  // inv_masses
                                  .Arg<ffi::Buffer<ffi::F64>>()  // mu
                                  .Arg<ffi::Buffer<ffi::F64>>()  // omega
                                  .Arg<ffi::Buffer<ffi::F64>>()  // j2
                                  .Arg<ffi::Buffer<ffi::F64>>()  // radius
                                  .Arg<ffi::Buffer<ffi::F64>>()  // times
                                  .Arg<ffi::Buffer<ffi::F64>>()  // climbers (9 x K)
                                  .Arg<ffi::Buffer<ffi::F64>>()  // coupling (r_min, reaction, feed_forward, tau)
                                  .Arg<ffi::Buffer<ffi::F64>>()  // tangents
                                  .Arg<ffi::Buffer<ffi::F64>>()  // anchor
                                  .Arg<ffi::Buffer<ffi::F64>>()  // a
                                  .Arg<ffi::Buffer<ffi::F64>>()  // b_sol
                                  .Arg<ffi::Buffer<ffi::F64>>()  // b_err
                                  .Attr<int64_t>("ssal")
                                  .Attr<int64_t>("friction")
                                  .Ret<ffi::Buffer<ffi::F64>>()  // y1
                                  .Ret<ffi::Buffer<ffi::F64>>()  // y_err
                                  .Ret<ffi::Buffer<ffi::F64>>()  // ks
                                  .Ret<ffi::Buffer<ffi::F64>>()  // f_last
                                  .Ret<ffi::Buffer<ffi::F64>>()  // finite
);

XLA_FFI_DEFINE_HANDLER_SYMBOL(TetherRkStep, RkStepImpl,
                              ffi::Ffi::Bind()
                                  .Arg<ffi::Buffer<ffi::F64>>()  // y0
                                  .Arg<ffi::Buffer<ffi::F64>>()  // f0
                                  .Arg<ffi::Buffer<ffi::F64>>()  // h
                                  .Arg<ffi::Buffer<ffi::F64>>()  // have_f0
                                  .Arg<ffi::Buffer<ffi::F64>>()  // rref
                                  .Arg<ffi::Buffer<ffi::F64>>()  // dref
                                  .Arg<ffi::Buffer<ffi::F64>>()  // stiffness
                                  .Arg<ffi::Buffer<ffi::F64>>()  // rest
                                  .Arg<ffi::Buffer<ffi::F64>>()  // damping
                                  .Arg<ffi::Buffer<ffi::F64>>()  // inv_masses
                                  .Arg<ffi::Buffer<ffi::F64>>()  // mu
                                  .Arg<ffi::Buffer<ffi::F64>>()  // omega
                                  .Arg<ffi::Buffer<ffi::F64>>()  // j2
                                  .Arg<ffi::Buffer<ffi::F64>>()  // radius
                                  .Arg<ffi::Buffer<ffi::F64>>()  // bodies
                                  .Arg<ffi::Buffer<ffi::F64>>()  // mu_bodies
                                  .Arg<ffi::Buffer<ffi::F64>>()  // a
                                  .Arg<ffi::Buffer<ffi::F64>>()  // b_sol
                                  .Arg<ffi::Buffer<ffi::F64>>()  // b_err
                                  .Attr<int64_t>("ssal")
                                  .Attr<int64_t>("n_bodies")
                                  .Ret<ffi::Buffer<ffi::F64>>()  // y1
                                  .Ret<ffi::Buffer<ffi::F64>>()  // y_err
                                  .Ret<ffi::Buffer<ffi::F64>>()  // ks
                                  .Ret<ffi::Buffer<ffi::F64>>()  // f_last
                                  .Ret<ffi::Buffer<ffi::F64>>()  // finite
);
