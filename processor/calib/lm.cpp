#include "processor/calib/lm.h"

#include <algorithm>

#include <Eigen/Cholesky>
#include <Eigen/Eigenvalues>

#include "core/result.h"

namespace fvv::calib::lm {

void Problem::add_block(double* data, int size) {
  FVV_CHECK(block_of(data) < 0);
  blocks_.push_back({data, size, std::vector<bool>(size, false), std::vector<int>(size, -1)});
}

int Problem::block_of(double* data) const {
  for (size_t i = 0; i < blocks_.size(); ++i) {
    if (blocks_[i].data == data) return static_cast<int>(i);
  }
  return -1;
}

void Problem::add_term(std::unique_ptr<Term> term, std::vector<double*> blocks) {
  FVV_CHECK(term->block_sizes().size() == blocks.size());
  TermEntry e;
  for (size_t i = 0; i < blocks.size(); ++i) {
    const int b = block_of(blocks[i]);
    FVV_CHECK(b >= 0 && blocks_[b].size == term->block_sizes()[i]);
    e.blocks.push_back(b);
  }
  e.term = std::move(term);
  terms_.push_back(std::move(e));
}

void Problem::set_constant(double* block) {
  const int b = block_of(block);
  FVV_CHECK(b >= 0);
  std::fill(blocks_[b].fixed.begin(), blocks_[b].fixed.end(), true);
}

void Problem::set_variable(double* block) {
  const int b = block_of(block);
  FVV_CHECK(b >= 0);
  std::fill(blocks_[b].fixed.begin(), blocks_[b].fixed.end(), false);
}

void Problem::set_constant_entries(double* block, const std::vector<int>& entries) {
  const int b = block_of(block);
  FVV_CHECK(b >= 0);
  for (int e : entries) blocks_[b].fixed.at(e) = true;
}

int Problem::index_free() {
  n_free_ = 0;
  for (auto& b : blocks_) {
    for (int i = 0; i < b.size; ++i) b.free_index[i] = b.fixed[i] ? -1 : n_free_++;
  }
  return n_free_;
}

double Problem::cost(int* residual_count) const {
  double c = 0;
  int n = 0;
  std::vector<const double*> ptr;
  std::vector<double> r;
  for (const auto& t : terms_) {
    ptr.clear();
    for (int b : t.blocks) ptr.push_back(blocks_[b].data);
    r.resize(t.term->residuals());
    if (!t.term->evaluate(ptr.data(), r.data(), nullptr)) {
      c += 1e30;
      continue;
    }
    for (double v : r) c += 0.5 * v * v;
    n += t.term->residuals();
  }
  if (residual_count) *residual_count = n;
  return c;
}

double Problem::normal_equations(const Options& o, Eigen::MatrixXd* H, Eigen::VectorXd* g) const {
  H->setZero(n_free_, n_free_);
  g->setZero(n_free_);
  double cost = 0;
  std::vector<const double*> ptr;
  std::vector<double> r, jac;
  std::vector<int> col;  // free index of each Jacobian column, -1 if fixed
  for (const auto& t : terms_) {
    ptr.clear();
    col.clear();
    for (int b : t.blocks) {
      ptr.push_back(blocks_[b].data);
      for (int i = 0; i < blocks_[b].size; ++i) col.push_back(blocks_[b].free_index[i]);
    }
    const int nr = t.term->residuals(), nc = static_cast<int>(col.size());
    r.resize(nr);
    jac.resize(static_cast<size_t>(nr) * nc);
    if (!t.term->evaluate(ptr.data(), r.data(), jac.data())) continue;
    double norm2 = 0;
    for (double v : r) norm2 += v * v;
    double w = 1.0;
    if (o.huber_px > 0 && norm2 > o.huber_px * o.huber_px) {
      const double norm = std::sqrt(norm2);
      w = o.huber_px / norm;
      cost += o.huber_px * (norm - 0.5 * o.huber_px);
    } else {
      cost += 0.5 * norm2;
    }
    for (int a = 0; a < nc; ++a) {
      if (col[a] < 0) continue;
      double ga = 0;
      for (int i = 0; i < nr; ++i) ga += jac[i * nc + a] * r[i];
      (*g)(col[a]) += w * ga;
      for (int b = a; b < nc; ++b) {
        if (col[b] < 0) continue;
        double h = 0;
        for (int i = 0; i < nr; ++i) h += jac[i * nc + a] * jac[i * nc + b];
        (*H)(col[a], col[b]) += w * h;
        if (col[a] != col[b]) (*H)(col[b], col[a]) += w * h;
      }
    }
  }
  return cost;
}

Summary Problem::solve(const Options& o) {
  Summary s;
  index_free();
  s.free_parameters = n_free_;
  s.initial_cost = cost(&s.residuals);
  if (n_free_ == 0) {
    s.final_cost = s.initial_cost;
    s.converged = true;
    return s;
  }
  Eigen::MatrixXd H;
  Eigen::VectorXd g;
  double lambda = 1e-4;
  std::vector<double> backup;
  auto robust_cost = [&] {
    if (o.huber_px <= 0) return cost();
    Eigen::MatrixXd h;
    Eigen::VectorXd gg;
    return normal_equations(o, &h, &gg);
  };
  double current = normal_equations(o, &H, &g);
  for (s.iterations = 0; s.iterations < o.max_iterations; ++s.iterations) {
    bool improved = false;
    for (int attempt = 0; attempt < 12 && !improved; ++attempt) {
      Eigen::MatrixXd A = H;
      for (int i = 0; i < n_free_; ++i) A(i, i) += lambda * std::max(H(i, i), 1e-12);
      const Eigen::VectorXd delta = A.ldlt().solve(-g);
      if (!delta.allFinite()) {
        lambda *= 10;
        continue;
      }
      backup.clear();
      for (auto& b : blocks_) {
        for (int i = 0; i < b.size; ++i) {
          backup.push_back(b.data[i]);
          if (b.free_index[i] >= 0) b.data[i] += delta(b.free_index[i]);
        }
      }
      const double trial = robust_cost();
      if (std::isfinite(trial) && trial < current) {
        const double decrease = (current - trial) / std::max(current, 1e-300);
        current = trial;
        lambda = std::max(lambda / 3, 1e-12);
        improved = true;
        if (decrease < o.function_tolerance) s.converged = true;
      } else {
        size_t k = 0;
        for (auto& b : blocks_) {
          for (int i = 0; i < b.size; ++i) b.data[i] = backup[k++];
        }
        lambda *= 6;
      }
    }
    if (!improved) {
      s.converged = true;  // no step reduces the cost: a minimum to machine precision
      break;
    }
    if (s.converged) break;
    current = normal_equations(o, &H, &g);
  }
  s.final_cost = cost();
  return s;
}

Eigen::MatrixXd Problem::covariance(const std::vector<std::pair<double*, int>>& entries) const {
  const_cast<Problem*>(this)->index_free();
  Eigen::MatrixXd H;
  Eigen::VectorXd g;
  normal_equations(Options{}, &H, &g);
  int n_res = 0;
  const double c = cost(&n_res);
  const double dof = std::max(1, n_res - n_free_);
  const double var = 2 * c / dof;
  Eigen::SelfAdjointEigenSolver<Eigen::MatrixXd> eig(H);
  const Eigen::VectorXd ev = eig.eigenvalues();
  const double tol = std::max(ev.maxCoeff(), 0.0) * 1e-14;
  Eigen::VectorXd inv = ev;
  for (int i = 0; i < ev.size(); ++i) inv(i) = ev(i) > tol ? 1.0 / ev(i) : 0.0;
  const Eigen::MatrixXd Hinv = eig.eigenvectors() * inv.asDiagonal() * eig.eigenvectors().transpose();
  const int m = static_cast<int>(entries.size());
  Eigen::MatrixXd out = Eigen::MatrixXd::Zero(m, m);
  std::vector<int> idx(m, -1);
  for (int i = 0; i < m; ++i) {
    const int b = block_of(entries[i].first);
    FVV_CHECK(b >= 0);
    idx[i] = blocks_[b].free_index.at(entries[i].second);
  }
  for (int i = 0; i < m; ++i) {
    for (int j = 0; j < m; ++j) {
      if (idx[i] >= 0 && idx[j] >= 0) out(i, j) = var * Hinv(idx[i], idx[j]);
    }
  }
  return out;
}

}  // namespace fvv::calib::lm
