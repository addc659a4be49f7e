// Baseline for the benchmarks: a per-particle C++ prediction loop in the style of Nav2 AMCL's
// differential odometry model, written for this benchmark (not taken from Nav2).
//
// Per update, the relative motion (rot1, trans, rot2) of the odometry is computed once; then
// every particle draws three Gaussian numbers and moves, one particle at a time, as AMCL does:
//
//   rot1_hat  = angle_diff(rot1, gauss(sqrt(a1 rot1_n^2 + a2 trans^2)))
//   trans_hat = trans - gauss(sqrt(a3 trans^2 + a4 rot1_n^2 + a4 rot2_n^2))
//   rot2_hat  = angle_diff(rot2, gauss(sqrt(a1 rot2_n^2 + a2 trans^2)))
//   x += trans_hat cos(yaw + rot1_hat); y += trans_hat sin(yaw + rot1_hat)
//   yaw += rot1_hat + rot2_hat
//
// with rot_n = min(|rot|, pi - |rot|) (driving backwards), rot1 = 0 below 1 cm of translation,
// angle_diff normalising both angles with atan2(sin, cos) and taking the shorter difference,
// and particles stored as {x, y, yaw, weight} records. The Gaussian is either the polar
// Box-Muller method on drand48() that keeps one of its two values and rejects w >= 1 (as the
// pf library's generator does) or std::normal_distribution on std::mt19937.
//
// The omnidirectional loop re-creates Nav2's OmniMotionModel::odometryUpdate in the same style:
// with delta = (dx, dy, angle_diff(yaw_now, yaw_prev)) of the odometry, t = |(dx, dy)| and
// r = delta[2], every particle draws
//
//   trans_hat  = t + gauss(sqrt(a3 t^2 + a4 r^2))
//   rot_hat    = r + gauss(sqrt(a1 r^2 + a2 t^2))
//   strafe_hat =     gauss(sqrt(a4 r^2 + a5 t^2))
//
// and moves along its own bearing b = angle_diff(atan2(dy, dx), yaw_prev) + yaw, recomputed
// for every particle as Nav2 does: x += trans_hat cos b + strafe_hat sin b,
// y += trans_hat sin b - strafe_hat cos b, yaw += rot_hat (not normalised).
//
// Usage: amcl_like_loop N REPEATS; prints "name N best_ns_per_particle checksum" lines.
//        amcl_like_loop sample MODEL N SEED x0 y0 yaw0 x1 y1 yaw1 ALPHA...: reads N start poses
//        (x, y, yaw as 3 N native doubles) from stdin, applies one update of MODEL (omni: 5
//        alphas; odometry: 4) from odometry pose 0 to pose 1 with the polar generator seeded
//        by srand48(SEED), writes the 3 N doubles of the new poses to stdout.

#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <random>
#include <vector>

namespace
{

struct Particle
{
  double pose[3];
  double weight;
};

double normalize_angle(double z) {return std::atan2(std::sin(z), std::cos(z));}

double angle_diff(double a, double b)
{
  a = normalize_angle(a);
  b = normalize_angle(b);
  const double d1 = a - b;
  double d2 = 2.0 * M_PI - std::fabs(d1);
  if (d1 > 0.0) {
    d2 = -d2;
  }
  return std::fabs(d1) < std::fabs(d2) ? d1 : d2;
}

struct PolarGaussian
{
  double operator()(double sigma)
  {
    double u, v, w;
    do {
      u = 2.0 * drand48() - 1.0;
      v = 2.0 * drand48() - 1.0;
      w = u * u + v * v;
    } while (w >= 1.0 || w == 0.0);
    return sigma * v * std::sqrt(-2.0 * std::log(w) / w);
  }
};

struct StdGaussian
{
  std::mt19937 engine{12345u};
  std::normal_distribution<double> normal{0.0, 1.0};
  double operator()(double sigma) {return sigma * normal(engine);}
};

template<class Gaussian>
void odometry_update(
  std::vector<Particle> & particles, const double odom_prev[3], const double odom_now[3],
  const double alpha[4], Gaussian & gauss)
{
  const double dx = odom_now[0] - odom_prev[0];
  const double dy = odom_now[1] - odom_prev[1];
  const double trans = std::sqrt(dx * dx + dy * dy);
  const double rot1 = trans < 0.01 ? 0.0 : angle_diff(std::atan2(dy, dx), odom_prev[2]);
  const double rot2 = angle_diff(odom_now[2] - odom_prev[2], rot1);
  const double rot1_n = std::min(std::fabs(angle_diff(rot1, 0.0)),
                                 std::fabs(angle_diff(rot1, M_PI)));
  const double rot2_n = std::min(std::fabs(angle_diff(rot2, 0.0)),
                                 std::fabs(angle_diff(rot2, M_PI)));
  const double sd_rot1 = std::sqrt(alpha[0] * rot1_n * rot1_n + alpha[1] * trans * trans);
  const double sd_trans = std::sqrt(alpha[2] * trans * trans + alpha[3] * rot1_n * rot1_n +
                                    alpha[3] * rot2_n * rot2_n);
  const double sd_rot2 = std::sqrt(alpha[0] * rot2_n * rot2_n + alpha[1] * trans * trans);
  for (Particle & p : particles) {
    const double rot1_hat = angle_diff(rot1, gauss(sd_rot1));
    const double trans_hat = trans - gauss(sd_trans);
    const double rot2_hat = angle_diff(rot2, gauss(sd_rot2));
    p.pose[0] += trans_hat * std::cos(p.pose[2] + rot1_hat);
    p.pose[1] += trans_hat * std::sin(p.pose[2] + rot1_hat);
    p.pose[2] += rot1_hat + rot2_hat;
  }
}

template<class Gaussian>
void omni_update(
  std::vector<Particle> & particles, const double odom_prev[3], const double odom_now[3],
  const double alpha[5], Gaussian & gauss)
{
  const double delta[3] = {odom_now[0] - odom_prev[0], odom_now[1] - odom_prev[1],
    angle_diff(odom_now[2], odom_prev[2])};
  const double old_yaw = odom_now[2] - delta[2];
  const double trans = std::sqrt(delta[0] * delta[0] + delta[1] * delta[1]);
  const double rot = delta[2];
  const double sd_trans = std::sqrt(alpha[2] * trans * trans + alpha[3] * rot * rot);
  const double sd_rot = std::sqrt(alpha[0] * rot * rot + alpha[1] * trans * trans);
  const double sd_strafe = std::sqrt(alpha[3] * rot * rot + alpha[4] * trans * trans);
  for (Particle & p : particles) {
    const double bearing = angle_diff(std::atan2(delta[1], delta[0]), old_yaw) + p.pose[2];
    const double cs = std::cos(bearing);
    const double sn = std::sin(bearing);
    const double trans_hat = trans + gauss(sd_trans);
    const double rot_hat = rot + gauss(sd_rot);
    const double strafe_hat = gauss(sd_strafe);
    p.pose[0] += trans_hat * cs + strafe_hat * sn;
    p.pose[1] += trans_hat * sn - strafe_hat * cs;
    p.pose[2] += rot_hat;
  }
}

// Table 5.3 of Probabilistic Robotics in the same per-particle style (AMCL has no velocity
// model; this is the loop a C++ port of the book would run).
template<class Gaussian>
void velocity_update(
  std::vector<Particle> & particles, double v, double w, double dt, const double alpha[6],
  Gaussian & gauss)
{
  const double sd_v = std::sqrt(alpha[0] * v * v + alpha[1] * w * w);
  const double sd_w = std::sqrt(alpha[2] * v * v + alpha[3] * w * w);
  const double sd_g = std::sqrt(alpha[4] * v * v + alpha[5] * w * w);
  for (Particle & p : particles) {
    const double v_hat = v + gauss(sd_v);
    const double w_hat = w + gauss(sd_w);
    const double g_hat = gauss(sd_g);
    const double theta = p.pose[2];
    if (std::fabs(w_hat) > 1e-9) {
      const double r = v_hat / w_hat;
      p.pose[0] += -r * std::sin(theta) + r * std::sin(theta + w_hat * dt);
      p.pose[1] += r * std::cos(theta) - r * std::cos(theta + w_hat * dt);
    } else {
      p.pose[0] += v_hat * dt * std::cos(theta);
      p.pose[1] += v_hat * dt * std::sin(theta);
    }
    p.pose[2] = normalize_angle(theta + w_hat * dt + g_hat * dt);
  }
}

template<class Gaussian>
void noise_only(std::vector<Particle> & particles, Gaussian & gauss)
{
  for (Particle & p : particles) {
    p.weight = gauss(1.0) + gauss(1.0) + gauss(1.0);
  }
}

double checksum(const std::vector<Particle> & particles)
{
  double sum = 0.0;
  for (const Particle & p : particles) {
    sum += p.pose[0] + p.pose[1] + p.pose[2] + p.weight;
  }
  return sum;
}

template<class Function>
void time_it(const char * name, std::vector<Particle> & particles, int repeats, Function f)
{
  f();  // warm-up
  double best = 1e300;
  for (int r = 0; r < repeats; ++r) {
    const auto start = std::chrono::steady_clock::now();
    f();
    const auto stop = std::chrono::steady_clock::now();
    best = std::min(best, std::chrono::duration<double>(stop - start).count());
  }
  std::printf(
    "%s %zu %.3f %.6g\n", name, particles.size(), best * 1e9 / particles.size(),
    checksum(particles));
}

}  // namespace

// The "sample" mode of the usage above (for the statistical parity tests).
int sample(int argc, char ** argv)
{
  if (argc < 11) {
    std::fprintf(stderr, "sample MODEL N SEED x0 y0 yaw0 x1 y1 yaw1 ALPHA...\n");
    return 2;
  }
  const bool omni = std::strcmp(argv[2], "omni") == 0;
  if (!omni && std::strcmp(argv[2], "odometry") != 0) {
    std::fprintf(stderr, "unknown model %s\n", argv[2]);
    return 2;
  }
  const int alphas = omni ? 5 : 4;
  if (argc != 11 + alphas) {
    std::fprintf(stderr, "%s needs %d alphas\n", argv[2], alphas);
    return 2;
  }
  const std::size_t n = std::strtoul(argv[3], nullptr, 10);
  srand48(std::strtol(argv[4], nullptr, 10));
  double odom_prev[3], odom_now[3], alpha[5];
  for (int k = 0; k < 3; ++k) {
    odom_prev[k] = std::strtod(argv[5 + k], nullptr);
    odom_now[k] = std::strtod(argv[8 + k], nullptr);
  }
  for (int k = 0; k < alphas; ++k) {
    alpha[k] = std::strtod(argv[11 + k], nullptr);
  }
  std::vector<double> poses(3 * n);
  if (std::fread(poses.data(), sizeof(double), poses.size(), stdin) != poses.size()) {
    std::fprintf(stderr, "expected %zu start poses on stdin\n", n);
    return 2;
  }
  std::vector<Particle> particles(n);
  for (std::size_t i = 0; i < n; ++i) {
    particles[i] = Particle{{poses[3 * i], poses[3 * i + 1], poses[3 * i + 2]}, 1.0 / n};
  }
  PolarGaussian polar;
  if (omni) {
    omni_update(particles, odom_prev, odom_now, alpha, polar);
  } else {
    odometry_update(particles, odom_prev, odom_now, alpha, polar);
  }
  for (std::size_t i = 0; i < n; ++i) {
    std::memcpy(&poses[3 * i], particles[i].pose, sizeof(particles[i].pose));
  }
  return std::fwrite(poses.data(), sizeof(double), poses.size(), stdout) == poses.size() ?
         0 : 1;
}

int main(int argc, char ** argv)
{
  if (argc > 1 && std::strcmp(argv[1], "sample") == 0) {
    return sample(argc, argv);
  }
  const std::size_t n = argc > 1 ? std::strtoul(argv[1], nullptr, 10) : 100000;
  const int repeats = argc > 2 ? std::atoi(argv[2]) : 5;
  srand48(1);
  std::vector<Particle> particles(n);
  for (std::size_t i = 0; i < n; ++i) {
    particles[i] = Particle{{drand48() - 0.5, drand48() - 0.5, 6.0 * drand48() - 3.0},
      1.0 / n};
  }
  const double odom_prev[3] = {0.0, 0.0, 0.0};
  const double odom_now[3] = {0.2, 0.05, 0.1};
  const double odometry_alpha[4] = {0.2, 0.2, 0.2, 0.2};
  const double velocity_alpha[6] = {0.1, 0.05, 0.05, 0.1, 0.02, 0.02};
  PolarGaussian polar;
  StdGaussian standard;
  time_it("odometry_polar", particles, repeats, [&] {
      odometry_update(particles, odom_prev, odom_now, odometry_alpha, polar);
    });
  time_it("odometry_std", particles, repeats, [&] {
      odometry_update(particles, odom_prev, odom_now, odometry_alpha, standard);
    });
  const double omni_alpha[5] = {0.2, 0.2, 0.2, 0.2, 0.2};
  time_it("omni_polar", particles, repeats, [&] {
      omni_update(particles, odom_prev, odom_now, omni_alpha, polar);
    });
  time_it("omni_std", particles, repeats, [&] {
      omni_update(particles, odom_prev, odom_now, omni_alpha, standard);
    });
  time_it("velocity_polar", particles, repeats, [&] {
      velocity_update(particles, 0.5, 0.3, 0.1, velocity_alpha, polar);
    });
  time_it("noise_polar", particles, repeats, [&] {noise_only(particles, polar);});
  time_it("noise_std", particles, repeats, [&] {noise_only(particles, standard);});
  return 0;
}
