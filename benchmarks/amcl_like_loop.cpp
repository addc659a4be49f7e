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
// Usage: amcl_like_loop N REPEATS; prints "name N best_ns_per_particle checksum" lines.

#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <cstdlib>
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

int main(int argc, char ** argv)
{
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
  time_it("velocity_polar", particles, repeats, [&] {
      velocity_update(particles, 0.5, 0.3, 0.1, velocity_alpha, polar);
    });
  time_it("noise_polar", particles, repeats, [&] {noise_only(particles, polar);});
  time_it("noise_std", particles, repeats, [&] {noise_only(particles, standard);});
  return 0;
}
