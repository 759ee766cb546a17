// Ceres peer of matchfuse's bundle adjuster (tools/bench_ba builds and runs it).
// Reads the text problem matchfuse writes (`matchfuse ba --generate`, or the
// `ba_problem.txt` of a run), builds the same residuals — (R·p + t − X) / σ
// per observation, autodiff — with the same robust loss and scale, the same
// start and the same gauge (fixed poses), solves with Levenberg–Marquardt and
// SPARSE_SCHUR (landmarks eliminated first), and prints one JSON line.
#include <ceres/ceres.h>
#include <ceres/rotation.h>

#include <chrono>
#include <cstdio>
#include <fstream>
#include <iostream>
#include <sstream>
#include <string>
#include <vector>

struct PointResidual {
  PointResidual(const double* p, double sigma) : px(p[0]), py(p[1]), pz(p[2]), inv_sigma(1.0 / sigma) {}
  template <typename T>
  bool operator()(const T* q, const T* t, const T* x, T* r) const {
    // q = (w, x, y, z) as Ceres's QuaternionRotatePoint expects.
    T p[3] = {T(px), T(py), T(pz)};
    T rp[3];
    ceres::UnitQuaternionRotatePoint(q, p, rp);
    for (int i = 0; i < 3; ++i) r[i] = (rp[i] + t[i] - x[i]) * T(inv_sigma);
    return true;
  }
  double px, py, pz, inv_sigma;
};

// ρ(s) = a² s / (a² + s), matchfuse's Geman–McClure.
class GemanMcClureLoss : public ceres::LossFunction {
 public:
  explicit GemanMcClureLoss(double a) : a2_(a * a) {}
  void Evaluate(double s, double rho[3]) const override {
    const double d = a2_ + s;
    rho[0] = a2_ * s / d;
    rho[1] = a2_ * a2_ / (d * d);
    rho[2] = -2.0 * a2_ * a2_ / (d * d * d);
  }

 private:
  double a2_;
};

int main(int argc, char** argv) {
  if (argc < 2) {
    std::cerr << "usage: ba_ceres PROBLEM.txt [max_iterations] [threads]\n";
    return 2;
  }
  std::ifstream in(argv[1]);
  if (!in) {
    std::cerr << argv[1] << ": cannot open\n";
    return 2;
  }
  const int max_iter = argc > 2 ? std::atoi(argv[2]) : 50;
  const int threads = argc > 3 ? std::atoi(argv[3]) : 2;
  size_t np, nl, no;
  std::string kernel;
  double scale;
  if (!(in >> np >> nl >> no >> kernel >> scale)) {
    std::cerr << argv[1] << ": line 1: expected `poses landmarks observations kernel scale`\n";
    return 2;
  }
  std::vector<double> q(4 * np), t(3 * np), x(3 * nl);
  std::vector<int> fixed(np);
  for (size_t i = 0; i < np; ++i) {
    in >> fixed[i] >> q[4 * i] >> q[4 * i + 1] >> q[4 * i + 2] >> q[4 * i + 3] >> t[3 * i] >> t[3 * i + 1] >> t[3 * i + 2];
  }
  for (size_t i = 0; i < nl; ++i) in >> x[3 * i] >> x[3 * i + 1] >> x[3 * i + 2];
  ceres::Problem::Options popt;
  popt.loss_function_ownership = ceres::DO_NOT_TAKE_OWNERSHIP;
  ceres::Problem problem(popt);
  ceres::LossFunction* loss = nullptr;
  if (kernel == "huber") loss = new ceres::HuberLoss(scale);
  else if (kernel == "cauchy") loss = new ceres::CauchyLoss(scale);
  else if (kernel == "geman_mcclure") loss = new GemanMcClureLoss(scale);
  else if (kernel != "squared") {
    std::cerr << argv[1] << ": line 1: unknown kernel " << kernel << "\n";
    return 2;
  }
  for (size_t k = 0; k < no; ++k) {
    size_t pose, lm;
    double p[3], sigma;
    if (!(in >> pose >> lm >> p[0] >> p[1] >> p[2] >> sigma) || pose >= np || lm >= nl) {
      std::cerr << argv[1] << ": observation " << k << ": bad line\n";
      return 2;
    }
    auto* cost = new ceres::AutoDiffCostFunction<PointResidual, 3, 4, 3, 3>(new PointResidual(p, sigma));
    problem.AddResidualBlock(cost, loss, &q[4 * pose], &t[3 * pose], &x[3 * lm]);
  }
  auto* manifold = new ceres::QuaternionManifold();  // (w, x, y, z), owned by the problem
  bool first = true;
  for (size_t i = 0; i < np; ++i) {
    if (!problem.HasParameterBlock(&q[4 * i])) continue;
    problem.SetManifold(&q[4 * i], manifold);
    (void)first;
    if (fixed[i]) {
      problem.SetParameterBlockConstant(&q[4 * i]);
      problem.SetParameterBlockConstant(&t[3 * i]);
    }
  }
  auto* ordering = new ceres::ParameterBlockOrdering;
  for (size_t i = 0; i < nl; ++i)
    if (problem.HasParameterBlock(&x[3 * i])) ordering->AddElementToGroup(&x[3 * i], 0);
  for (size_t i = 0; i < np; ++i) {
    if (!problem.HasParameterBlock(&q[4 * i])) continue;
    ordering->AddElementToGroup(&q[4 * i], 1);
    ordering->AddElementToGroup(&t[3 * i], 1);
  }
  ceres::Solver::Options opt;
  opt.linear_solver_type = ceres::SPARSE_SCHUR;
  opt.linear_solver_ordering.reset(ordering);
  opt.trust_region_strategy_type = ceres::LEVENBERG_MARQUARDT;
  opt.max_num_iterations = max_iter;
  opt.function_tolerance = 1e-7;
  opt.num_threads = threads;
  opt.minimizer_progress_to_stdout = false;
  ceres::Solver::Summary s;
  auto t0 = std::chrono::steady_clock::now();
  ceres::Solve(opt, &problem, &s);
  double secs = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
  const int iters = s.num_successful_steps + s.num_unsuccessful_steps;
  std::printf(
      "{\"initial_cost\":%.10e,\"final_cost\":%.10e,\"iterations\":%d,\"accepted\":%d,\"seconds\":%.6f,"
      "\"preprocessor_seconds\":%.6f,\"seconds_per_iteration\":%.6f,\"termination\":\"%s\"}\n",
      s.initial_cost, s.final_cost, iters, s.num_successful_steps, secs, s.preprocessor_time_in_seconds,
      (s.minimizer_time_in_seconds) / std::max(iters, 1), ceres::TerminationTypeToString(s.termination_type));
  delete loss;
  return 0;
}
