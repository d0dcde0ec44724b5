// A small Levenberg-Marquardt least-squares solver for calibration problems (Tsai's refinement,
// the rig's bundle adjustment), with automatic differentiation through Ceres' Jet type.
//
// Why not ceres::Solve: Debian's libceres.a is built for baseline x86-64 (Eigen aligned to 16
// bytes) while fvv builds with -march=native (AVX-512: Eigen aligned to 64 bytes). Both define the
// same Eigen template instantiations, the linker keeps one of each, and memory allocated by one
// alignment regime is freed by the other (a "double free or corruption" abort in Ceres' covariance
// code, seen here). Only Ceres' header-only Jet is used, compiled with the rest of fvv.
//
// Parameters live in caller-owned blocks of doubles; each residual term reads a fixed list of
// blocks. The normal equations are accumulated densely over the free parameters (a few hundred
// for an 8-camera rig), solved by LDLT with Marquardt's diagonal damping. Robust loss: Huber on
// the norm of each term's residual vector (iteratively reweighted).
#pragma once

#include <array>
#include <cmath>
#include <memory>
#include <vector>

#include <Eigen/Core>
#include <ceres/jet.h>

namespace fvv::calib::lm {

// One residual term: `residuals` values from the blocks it reads.
class Term {
 public:
  virtual ~Term() = default;
  virtual int residuals() const = 0;
  // The sizes of the blocks it reads, in order.
  virtual const std::vector<int>& block_sizes() const = 0;
  // residual[residuals()], jacobian row-major residuals() x sum(block sizes) (columns in block
  // order), or null.
  virtual bool evaluate(const double* const* blocks, double* residual, double* jacobian) const = 0;
};

// A Term from a functor with a templated `bool operator()(const T* b0, ..., T* residual)`,
// differentiated with Jets: NR residuals, block sizes Sizes...
template <typename Functor, int NR, int... Sizes>
class AutoDiffTerm : public Term {
 public:
  explicit AutoDiffTerm(Functor f) : f_(std::move(f)), sizes_{Sizes...} {}
  int residuals() const override { return NR; }
  const std::vector<int>& block_sizes() const override { return sizes_; }
  bool evaluate(const double* const* blocks, double* residual, double* jacobian) const override {
    constexpr int kN = (Sizes + ...);
    using J = ceres::Jet<double, kN>;
    if (!jacobian) {
      return call<double>(blocks, residual, std::make_index_sequence<sizeof...(Sizes)>{});
    }
    std::array<J, kN> x;
    const std::array<int, sizeof...(Sizes)> sz{Sizes...};
    int k = 0;
    std::array<const J*, sizeof...(Sizes)> ptr;
    for (size_t b = 0; b < sz.size(); ++b) {
      ptr[b] = x.data() + k;
      for (int i = 0; i < sz[b]; ++i, ++k) x[k] = J(blocks[b][i], k);
    }
    J r[NR];
    if (!call_jet(ptr, r, std::make_index_sequence<sizeof...(Sizes)>{})) return false;
    for (int i = 0; i < NR; ++i) {
      residual[i] = r[i].a;
      for (int c = 0; c < kN; ++c) jacobian[i * kN + c] = r[i].v[c];
    }
    return true;
  }

 private:
  template <typename T, size_t... I>
  bool call(const double* const* blocks, T* residual, std::index_sequence<I...>) const {
    return f_(blocks[I]..., residual);
  }
  template <typename P, typename J, size_t... I>
  bool call_jet(const P& ptr, J* residual, std::index_sequence<I...>) const {
    return f_(ptr[I]..., residual);
  }
  Functor f_;
  std::vector<int> sizes_;
};

// x_out = rotation(angle_axis) * x (Rodrigues; first order near angle 0), for doubles and Jets.
template <typename T>
void angle_axis_rotate(const T* aa, const T* x, T* out) {
  const T theta2 = aa[0] * aa[0] + aa[1] * aa[1] + aa[2] * aa[2];
  if (theta2 > T(1e-20)) {
    using std::cos;
    using std::sin;
    using std::sqrt;
    const T theta = sqrt(theta2);
    const T c = cos(theta), s = sin(theta);
    const T w[3] = {aa[0] / theta, aa[1] / theta, aa[2] / theta};
    const T wx[3] = {w[1] * x[2] - w[2] * x[1], w[2] * x[0] - w[0] * x[2], w[0] * x[1] - w[1] * x[0]};
    const T d = (w[0] * x[0] + w[1] * x[1] + w[2] * x[2]) * (T(1) - c);
    for (int i = 0; i < 3; ++i) out[i] = x[i] * c + wx[i] * s + w[i] * d;
  } else {
    const T wx[3] = {aa[1] * x[2] - aa[2] * x[1], aa[2] * x[0] - aa[0] * x[2], aa[0] * x[1] - aa[1] * x[0]};
    for (int i = 0; i < 3; ++i) out[i] = x[i] + wx[i];
  }
}

struct Options {
  int max_iterations = 100;
  double function_tolerance = 1e-12;  // relative cost decrease that ends the iteration
  double huber_px = 0;                // > 0: Huber loss on each term's residual norm
};

struct Summary {
  int iterations = 0;
  double initial_cost = 0, final_cost = 0;  // 0.5 * sum of squared (unweighted) residuals
  int residuals = 0, free_parameters = 0;
  bool converged = false;
};

class Problem {
 public:
  // Registers a block of `size` doubles at `data` (caller-owned, must outlive the problem).
  void add_block(double* data, int size);
  // Adds a term reading these blocks (each added before); the problem owns the term.
  void add_term(std::unique_ptr<Term> term, std::vector<double*> blocks);
  // Holds a whole block, or single entries of a block, fixed.
  void set_constant(double* block);
  void set_variable(double* block);
  void set_constant_entries(double* block, const std::vector<int>& entries);

  Summary solve(const Options& options);
  // 0.5 * sum of squared residuals now, and the count of residuals.
  double cost(int* residual_count = nullptr) const;
  // Covariance of the free parameters at the current point, sigma^2 (J^T J)^-1 with sigma^2 the
  // residual variance; `entries` (block, index) pairs select the rows and columns returned
  // (fixed entries get 0). Pseudo-inverse for rank-deficient problems.
  Eigen::MatrixXd covariance(const std::vector<std::pair<double*, int>>& entries) const;

 private:
  struct Block {
    double* data;
    int size;
    std::vector<bool> fixed;
    std::vector<int> free_index;  // -1 for fixed
  };
  struct TermEntry {
    std::unique_ptr<Term> term;
    std::vector<int> blocks;
  };
  int index_free();
  // Accumulates J^T W J and J^T W r over the free parameters; returns the weighted cost.
  double normal_equations(const Options& o, Eigen::MatrixXd* H, Eigen::VectorXd* g) const;
  int block_of(double* data) const;

  std::vector<Block> blocks_;
  std::vector<TermEntry> terms_;
  int n_free_ = 0;
};

}  // namespace fvv::calib::lm
