#include "core/gl/gl_test_util.h"

#include <algorithm>
#include <cmath>

namespace fvv::gl::testing {

std::unique_ptr<Context> GlTest::context_;
std::string GlTest::error_;

void GlTest::SetUpTestSuite() {
  if (context_) return;
  ContextOptions options;
  options.debug = true;
  auto made = Context::create(options);
  if (made.ok()) {
    context_ = std::move(made).value();
  } else {
    error_ = made.error().message;
  }
}

void GlTest::TearDownTestSuite() { context_.reset(); }

void GlTest::SetUp() {
  if (!context_) {
    if (std::getenv("FVV_REQUIRE_GL") != nullptr) {
      FAIL() << "FVV_REQUIRE_GL is set but no GL context: " << error_;
    }
    GTEST_SKIP() << "no OpenGL 4.5 context (set FVV_REQUIRE_GL=1 to fail instead): " << error_;
  }
  ASSERT_TRUE(context_->make_current().ok());
  context_->take_debug_messages();
}

void GlTest::TearDown() {
  if (!context_) return;
  for (const DebugMessage& m : context_->take_debug_messages()) {
    EXPECT_NE(m.type, static_cast<GLenum>(GL_DEBUG_TYPE_ERROR)) << m.to_string();
  }
  EXPECT_TRUE(check_gl_error("end of test").ok());
}

Camera look_at(const std::string& id, int width, int height, double focal_px,
               const Eigen::Vector3d& center, const Eigen::Vector3d& target,
               const Distortion& distortion) {
  const Eigen::Vector3d z = (target - center).normalized();
  const Eigen::Vector3d x = z.cross(Eigen::Vector3d::UnitZ()).normalized();
  const Eigen::Vector3d y = z.cross(x);
  Eigen::Matrix3d R;
  R.row(0) = x.transpose();
  R.row(1) = y.transpose();
  R.row(2) = z.transpose();
  Intrinsics k{focal_px, focal_px * 1.01, 0.5 * (width - 1) + 3.3, 0.5 * (height - 1) - 2.1};
  auto camera = Camera::create(id, width, height, k, distortion, R, -R * center);
  EXPECT_TRUE(camera.ok()) << camera.error().message;
  return std::move(camera).value();
}

namespace {

// Top-left rule in image coordinates (v down) for a triangle whose vertices are ordered so that
// its edge functions are positive inside: an edge owns the centres on it when it is a top edge
// (horizontal, the triangle below it) or a left edge.
bool owns_edge(const Eigen::Vector2d& a, const Eigen::Vector2d& b) {
  const Eigen::Vector2d d = b - a;
  // With e(p) = cross(b - a, p - a) > 0 inside and v down, this orientation is clockwise on
  // screen: a top edge runs in +x, a left edge runs in -y (up).
  return (d.y() == 0.0 && d.x() > 0.0) || d.y() < 0.0;
}

double edge(const Eigen::Vector2d& a, const Eigen::Vector2d& b, const Eigen::Vector2d& p) {
  return (b.x() - a.x()) * (p.y() - a.y()) - (b.y() - a.y()) * (p.x() - a.x());
}

}  // namespace

ByteMask rasterize_reference(std::span<const std::optional<Eigen::Vector2d>> pixels,
                             std::span<const std::array<std::uint32_t, 3>> triangles, int width,
                             int height) {
  ByteMask mask(width, height);
  for (const auto& t : triangles) {
    if (!pixels[t[0]] || !pixels[t[1]] || !pixels[t[2]]) continue;
    Eigen::Vector2d a = *pixels[t[0]], b = *pixels[t[1]], c = *pixels[t[2]];
    const double area = edge(a, b, c);
    // Facing the camera means negative area in image coordinates (see camera_projection.h);
    // reorder to b <-> c so that edge functions are positive inside.
    if (!(area < 0.0)) continue;
    std::swap(b, c);
    const int x0 = std::max(0, static_cast<int>(std::ceil(std::min({a.x(), b.x(), c.x()}))));
    const int x1 =
        std::min(width - 1, static_cast<int>(std::floor(std::max({a.x(), b.x(), c.x()}))));
    const int y0 = std::max(0, static_cast<int>(std::ceil(std::min({a.y(), b.y(), c.y()}))));
    const int y1 =
        std::min(height - 1, static_cast<int>(std::floor(std::max({a.y(), b.y(), c.y()}))));
    const bool own_ab = owns_edge(a, b), own_bc = owns_edge(b, c), own_ca = owns_edge(c, a);
    for (int y = y0; y <= y1; ++y) {
      for (int x = x0; x <= x1; ++x) {
        const Eigen::Vector2d p(x, y);
        const double e0 = edge(a, b, p), e1 = edge(b, c, p), e2 = edge(c, a, p);
        const bool in0 = e0 > 0.0 || (e0 == 0.0 && own_ab);
        const bool in1 = e1 > 0.0 || (e1 == 0.0 && own_bc);
        const bool in2 = e2 > 0.0 || (e2 == 0.0 && own_ca);
        if (in0 && in1 && in2) mask.at(x, y) = 1;
      }
    }
  }
  return mask;
}

ByteMask exact_distorted_silhouette(const body::Mesh& mesh, const Camera& pinhole,
                                    const Camera& distorted) {
  // Front-facing projected triangles, ordered so that edge functions are positive inside.
  struct Tri {
    Eigen::Vector2d a, b, c;
  };
  std::vector<Tri> tris;
  for (const auto& t : mesh.triangles) {
    const auto a = pinhole.project(mesh.vertices[t[0]].cast<double>());
    const auto b = pinhole.project(mesh.vertices[t[1]].cast<double>());
    const auto c = pinhole.project(mesh.vertices[t[2]].cast<double>());
    if (!a || !b || !c || !(edge(*a, *b, *c) < 0.0)) continue;
    tris.push_back({*a, *c, *b});
  }
  // Bins of 4x4 pinhole pixels over a margin around the image.
  constexpr int kBin = 4, kMargin = 64;
  const int bins_x = (pinhole.width() + 2 * kMargin) / kBin + 1;
  const int bins_y = (pinhole.height() + 2 * kMargin) / kBin + 1;
  std::vector<std::vector<int>> bins(static_cast<std::size_t>(bins_x * bins_y));
  auto bin_of = [&](double v, int count) {
    return std::clamp(static_cast<int>(std::floor((v + kMargin) / kBin)), 0, count - 1);
  };
  for (std::size_t i = 0; i < tris.size(); ++i) {
    const Tri& t = tris[i];
    const int x0 = bin_of(std::min({t.a.x(), t.b.x(), t.c.x()}), bins_x);
    const int x1 = bin_of(std::max({t.a.x(), t.b.x(), t.c.x()}), bins_x);
    const int y0 = bin_of(std::min({t.a.y(), t.b.y(), t.c.y()}), bins_y);
    const int y1 = bin_of(std::max({t.a.y(), t.b.y(), t.c.y()}), bins_y);
    for (int by = y0; by <= y1; ++by) {
      for (int bx = x0; bx <= x1; ++bx) bins[by * bins_x + bx].push_back(static_cast<int>(i));
    }
  }
  ByteMask mask(distorted.width(), distorted.height());
  for (int y = 0; y < distorted.height(); ++y) {
    for (int x = 0; x < distorted.width(); ++x) {
      const auto p = distorted.undistort_pixel({x, y});
      if (!p) continue;
      for (int i : bins[bin_of(p->y(), bins_y) * bins_x + bin_of(p->x(), bins_x)]) {
        const Tri& t = tris[static_cast<std::size_t>(i)];
        if (edge(t.a, t.b, *p) >= 0.0 && edge(t.b, t.c, *p) >= 0.0 && edge(t.c, t.a, *p) >= 0.0) {
          mask.at(x, y) = 1;
          break;
        }
      }
    }
  }
  return mask;
}

MaskComparison compare_masks(const BitMask& gpu, const ByteMask& reference) {
  MaskComparison c;
  std::size_t inter = 0, uni = 0;
  for (int y = 0; y < reference.height; ++y) {
    for (int x = 0; x < reference.width; ++x) {
      const bool r = reference.at(x, y) != 0, g = gpu.get(x, y);
      c.reference_count += r;
      inter += r && g;
      uni += r || g;
      if (r == g) continue;
      ++c.differing;
      bool uniform = true;
      for (int dy = -1; dy <= 1; ++dy) {
        for (int dx = -1; dx <= 1; ++dx) {
          const int xx = std::clamp(x + dx, 0, reference.width - 1);
          const int yy = std::clamp(y + dy, 0, reference.height - 1);
          uniform &= (reference.at(xx, yy) != 0) == r;
        }
      }
      c.differing_off_boundary += uniform;
    }
  }
  c.iou = uni == 0 ? 1.0 : static_cast<double>(inter) / static_cast<double>(uni);
  return c;
}

TriangleBins::TriangleBins(const Camera& camera, std::span<const Eigen::Vector3f> vertices,
                           std::span<const std::array<std::uint32_t, 3>> triangles)
    : bins_x_((camera.width() + kBin - 1) / kBin),
      bins_y_((camera.height() + kBin - 1) / kBin),
      bins_(static_cast<std::size_t>(bins_x_ * bins_y_)) {
  for (std::size_t i = 0; i < triangles.size(); ++i) {
    double x0 = 1e300, y0 = 1e300, x1 = -1e300, y1 = -1e300;
    bool behind = false;
    for (std::uint32_t v : triangles[i]) {
      const Eigen::Vector3d x_cam = camera.to_camera(vertices[v].cast<double>());
      const auto p = camera.project(vertices[v].cast<double>());
      if (x_cam.z() <= 0.0 || !p) {
        behind = true;
        break;
      }
      x0 = std::min(x0, p->x());
      y0 = std::min(y0, p->y());
      x1 = std::max(x1, p->x());
      y1 = std::max(y1, p->y());
    }
    auto bin = [](double v, int count) {
      return std::clamp(static_cast<int>(std::floor((v + 0.5) / kBin)), 0, count - 1);
    };
    const int bx0 = behind ? 0 : bin(x0 - 1.0, bins_x_),
              bx1 = behind ? bins_x_ - 1 : bin(x1 + 1.0, bins_x_);
    const int by0 = behind ? 0 : bin(y0 - 1.0, bins_y_),
              by1 = behind ? bins_y_ - 1 : bin(y1 + 1.0, bins_y_);
    for (int by = by0; by <= by1; ++by) {
      for (int bx = bx0; bx <= bx1; ++bx) {
        bins_[static_cast<std::size_t>(by * bins_x_ + bx)].push_back(static_cast<int>(i));
      }
    }
  }
}

const std::vector<int>& TriangleBins::at(int x, int y) const {
  const int bx = std::clamp(x / kBin, 0, bins_x_ - 1), by = std::clamp(y / kBin, 0, bins_y_ - 1);
  return bins_[static_cast<std::size_t>(by * bins_x_ + bx)];
}

std::optional<double> ray_cast(const Ray& ray, std::span<const Eigen::Vector3f> vertices,
                               std::span<const std::array<std::uint32_t, 3>> triangles,
                               std::span<const int> candidates, double* min_barycentric) {
  std::optional<double> best;
  for (int index : candidates) {
    const auto& t = triangles[static_cast<std::size_t>(index)];
    const Eigen::Vector3d a = vertices[t[0]].cast<double>();
    const Eigen::Vector3d e1 = vertices[t[1]].cast<double>() - a;
    const Eigen::Vector3d e2 = vertices[t[2]].cast<double>() - a;
    const Eigen::Vector3d p = ray.direction.cross(e2);
    const double det = e1.dot(p);
    if (std::abs(det) < 1e-18) continue;
    const Eigen::Vector3d s = ray.origin - a;
    const double u = s.dot(p) / det;
    if (u < 0.0 || u > 1.0) continue;
    const Eigen::Vector3d q = s.cross(e1);
    const double v = ray.direction.dot(q) / det;
    if (v < 0.0 || u + v > 1.0) continue;
    const double dist = e2.dot(q) / det;
    if (dist <= 0.0 || (best && dist >= *best)) continue;
    best = dist;
    *min_barycentric = std::min({u, v, 1.0 - u - v});
  }
  return best;
}

}  // namespace fvv::gl::testing
