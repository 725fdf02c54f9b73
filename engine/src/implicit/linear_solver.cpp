// The implicit step's linear solvers behind LinearSolver: preconditioned CG with a
// fixed preconditioner, or with the automatic choice between block-Jacobi and AMG.
#include <algorithm>
#include <stdexcept>

#include "implicit/amg.hpp"
#include "psys/implicit.hpp"

namespace psys {

namespace {

class PcgSolver final : public LinearSolver {
 public:
  explicit PcgSolver(Preconditioner pc) : pc_(pc) {}

  CgStats solve(const Execution& ex, const SystemMatrix& A, std::span<const Vec2> b, std::span<Vec2> x,
                double tolerance, int max_iterations, Profiler* profiler) override {
    switch (pc_) {
      case Preconditioner::amg: return solve_amg(ex, A, b, x, tolerance, max_iterations, profiler);
      case Preconditioner::automatic: break;
      default: return cg_.solve(ex, A, pc_, b, x, tolerance, max_iterations, profiler);
    }
    // Automatic: block-Jacobi iterations are cheap, but their number grows with the
    // square root of the condition number, which grows with h^2 k / m and with the
    // body's size in particles; AMG's stays nearly constant at several times the
    // cost of one. Block-Jacobi is tried first, up to kAutoSwitchIterations; a solve
    // that needs more goes on from where it stopped with AMG, and so do all later
    // solves. The switch is carried state (checkpoints keep it).
    if (amg_chosen_) return solve_amg(ex, A, b, x, tolerance, max_iterations, profiler);
    const int first = std::min(max_iterations, kAutoSwitchIterations);
    const CgStats bj = cg_.solve(ex, A, Preconditioner::block_jacobi, b, x, tolerance, first, profiler);
    if (bj.converged || first == max_iterations || !std::isfinite(bj.relative_residual)) return bj;
    amg_chosen_ = true;
    CgStats st = solve_amg(ex, A, b, x, tolerance, max_iterations - bj.iterations, profiler);
    st.iterations += bj.iterations;
    return st;
  }

  void reset() override {
    amg_.reset();
    amg_chosen_ = false;
  }
  std::vector<double> carried_state() const override {
    return pc_ == Preconditioner::automatic ? std::vector<double>{amg_chosen_ ? 1.0 : 0.0} : std::vector<double>{};
  }
  std::size_t carried_state_size() const override { return pc_ == Preconditioner::automatic ? 1 : 0; }
  void restore_carried_state(std::span<const double> s) override {
    if (s.size() != carried_state_size() || (!s.empty() && s[0] != 0.0 && s[0] != 1.0))
      throw std::invalid_argument("not the state of the " + std::string(to_string(pc_)) + " preconditioner");
    amg_chosen_ = !s.empty() && s[0] == 1.0;
  }

 private:
  CgStats solve_amg(const Execution& ex, const SystemMatrix& A, std::span<const Vec2> b, std::span<Vec2> x,
                    double tolerance, int max_iterations, Profiler* profiler) {
    amg_.update(ex, A, profiler);
    return cg_.solve(ex, A, amg_, b, x, tolerance, max_iterations, profiler);
  }

  Preconditioner pc_;
  ConjugateGradient cg_;
  detail::Amg amg_;
  bool amg_chosen_ = false;  // automatic: AMG from now on
};

}  // namespace

std::unique_ptr<LinearSolver> make_linear_solver(Preconditioner pc) { return std::make_unique<PcgSolver>(pc); }

}  // namespace psys
