#include "processor/track/raster.h"

#include <algorithm>
#include <cmath>
#include <limits>
#include <utility>

namespace fvv::track {
namespace {

std::int64_t floor_div(std::int64_t n, std::int64_t d) {  // d > 0
  const std::int64_t q = n / d;
  return (n % d != 0 && n < 0) ? q - 1 : q;
}
int ceil_div16(std::int32_t n) { return static_cast<int>(floor_div(std::int64_t{n} + 15, 16)); }

// Calls f(y, x) for every pixel row y in [0, height) whose centre row Y = 16 y lies in the
// half-open span [p.y, q.y) of the edge p -> q (p.y < q.y), with x = ceil(X / 16), X the edge's
// crossing of that row: the first pixel whose centre is at or right of the edge. Exact integer
// arithmetic (quotient and remainder stepped per row), so no rounding can move a crossing.
template <typename F>
void walk_edge(const Fixed2& p, const Fixed2& q, int height, F&& f) {
  int y_begin = std::max(ceil_div16(p.y), 0);
  const int y_end = std::min(ceil_div16(q.y), height);
  if (y_begin >= y_end) return;
  const std::int64_t dy = std::int64_t{q.y} - p.y;
  const std::int64_t dx = std::int64_t{q.x} - p.x;
  const std::int64_t d = kSubpixel * dy;
  // x >= X / 16  <=>  x * 16 * dy >= p.x * dy + dx * (Y - p.y) = n.
  const std::int64_t n = std::int64_t{p.x} * dy + dx * (std::int64_t{kSubpixel} * y_begin - p.y);
  std::int64_t quotient = floor_div(n, d);
  std::int64_t remainder = n - quotient * d;
  if (y_end - y_begin == 1) {
    f(y_begin, static_cast<std::int32_t>(quotient + (remainder != 0)));
    return;
  }
  const std::int64_t step = kSubpixel * dx;
  const std::int64_t step_q = floor_div(step, d);
  const std::int64_t step_r = step - step_q * d;
  for (int y = y_begin; y < y_end; ++y) {
    f(y, static_cast<std::int32_t>(quotient + (remainder != 0)));
    quotient += step_q;
    remainder += step_r;
    if (remainder >= d) {
      remainder -= d;
      ++quotient;
    }
  }
}

void grow(PixelBox* box, int y, int x0, int x1) {
  if (box->x0 >= box->x1) {
    *box = {x0, y, x1, y + 1};
    return;
  }
  box->x0 = std::min(box->x0, x0);
  box->x1 = std::max(box->x1, x1);
  box->y0 = std::min(box->y0, y);
  box->y1 = std::max(box->y1, y + 1);
}

// Fills [min(xa, xb), max(xa, xb)) of row y, clamped to the mask.
void fill_between(BitMask* mask, PixelBox* box, int y, int xa, int xb) {
  int x0 = std::max(std::min(xa, xb), 0);
  int x1 = std::min(std::max(xa, xb), mask->width());
  if (x0 >= x1) return;
  mask->set_span(y, x0, x1);
  grow(box, y, x0, x1);
}

}  // namespace

int level_size(int size, int level) { return (size + (1 << level) - 1) >> level; }

void project_fixed(const Camera& camera, int level, std::span<const Eigen::Vector3f> points,
                   std::vector<Eigen::Vector2f>* scratch_px, std::vector<float>* scratch_depth,
                   std::span<Fixed2> out) {
  scratch_px->resize(points.size());
  scratch_depth->resize(points.size());
  camera.project_batch(points, *scratch_px, *scratch_depth);
  const float scale = 1.0f / static_cast<float>(1 << level);
  const float x_max = static_cast<float>(kSubpixel * (level_size(camera.width(), level) + kGuardPx));
  const float y_max = static_cast<float>(kSubpixel * (level_size(camera.height(), level) + kGuardPx));
  const float lo = static_cast<float>(-kSubpixel * kGuardPx);
  // Branch-free, so that it vectorizes: a point that fails is computed like the others (from 0)
  // and replaced by the invalid vertex.
  if (points.empty()) return;
  static_assert(sizeof(Eigen::Vector2f) == 2 * sizeof(float) && sizeof(Fixed2) == 8);
  const float* __restrict px = reinterpret_cast<const float*>(scratch_px->data());  // x0 y0 x1 ...
  const float* __restrict depth = scratch_depth->data();
  std::int32_t* __restrict o = reinterpret_cast<std::int32_t*>(out.data());       // x0 y0 x1 ...
  const float near = static_cast<float>(kNearM);
  constexpr float kFloatMax = std::numeric_limits<float>::max();  // |x| <= it: finite
  const std::size_t n = points.size();
  for (std::size_t i = 0; i < n; ++i) {
    const float x = px[2 * i], y = px[2 * i + 1];
    // NaN pixels (behind the camera) fail every comparison and are invalid too.
    const bool ok = (depth[i] >= near) & (std::fabs(x) <= kFloatMax) & (std::fabs(y) <= kFloatMax);
    const float u = std::min(std::max(((x + 0.5f) * scale - 0.5f) * kSubpixel, lo), x_max);
    const float v = std::min(std::max(((y + 0.5f) * scale - 0.5f) * kSubpixel, lo), y_max);
    const auto xi = static_cast<std::int32_t>(std::nearbyint(ok ? u : 0.0f));
    const auto yi = static_cast<std::int32_t>(std::nearbyint(ok ? v : 0.0f));
    o[2 * i] = ok ? xi : kInvalid;
    o[2 * i + 1] = ok ? yi : kInvalid;
  }
}

void rasterize_triangle(const Fixed2& a, const Fixed2& b, const Fixed2& c, BitMask* mask,
                        PixelBox* box) {
  std::array<Fixed2, 3> v{a, b, c};
  std::sort(v.begin(), v.end(), [](const Fixed2& p, const Fixed2& q) { return p.y < q.y; });
  if (v[0].y == v[2].y) return;  // no area, no rows
  // The long edge's crossings, one per row it spans, then the two short edges against them.
  thread_local std::vector<std::int32_t> long_x;
  const int y_first = std::max(ceil_div16(v[0].y), 0);
  long_x.clear();
  walk_edge(v[0], v[2], mask->height(), [](int, std::int32_t x) { long_x.push_back(x); });
  auto short_edge = [&](const Fixed2& p, const Fixed2& q) {
    if (p.y == q.y) return;
    walk_edge(p, q, mask->height(), [&](int y, std::int32_t x) {
      fill_between(mask, box, y, long_x[static_cast<std::size_t>(y - y_first)], x);
    });
  };
  short_edge(v[0], v[1]);
  short_edge(v[1], v[2]);
}

SilhouetteRasterizer::SilhouetteRasterizer(std::span<const Triangle> triangles, int vertex_count)
    : triangles_(triangles.begin(), triangles.end()), front_(triangles.size() + 1, 0) {
  // Undirected edges keyed by (a, b), a < b: sort the 3 n directed edges and group them.
  std::vector<std::array<std::uint32_t, 4>> directed;  // a, b, triangle, runs a -> b
  directed.reserve(triangles.size() * 3);
  for (std::size_t t = 0; t < triangles.size(); ++t) {
    for (int k = 0; k < 3; ++k) {
      std::uint32_t p = triangles[t][k], q = triangles[t][(k + 1) % 3];
      FVV_CHECK(p < static_cast<std::uint32_t>(vertex_count) &&
                q < static_cast<std::uint32_t>(vertex_count));
      const bool forward = p < q;
      if (!forward) std::swap(p, q);
      directed.push_back({p, q, static_cast<std::uint32_t>(t), forward ? 1u : 0u});
    }
  }
  std::sort(directed.begin(), directed.end());
  const auto sentinel = static_cast<std::int32_t>(triangles.size());
  for (std::size_t i = 0; i < directed.size();) {
    std::size_t j = i;
    const std::uint32_t a = directed[i][0], b = directed[i][1];
    const auto edge = static_cast<std::int32_t>(edge_a_.size());
    edge_a_.push_back(a);
    edge_b_.push_back(b);
    edge_t0_.push_back(sentinel);
    edge_t1_.push_back(sentinel);
    edge_s0_.push_back(0);
    edge_s1_.push_back(0);
    for (; j < directed.size() && directed[j][0] == a && directed[j][1] == b; ++j) {
      const auto t = static_cast<std::int32_t>(directed[j][2]);
      const std::int8_t s = directed[j][3] ? 1 : -1;
      if (j == i) {
        edge_t0_.back() = t, edge_s0_.back() = s;
      } else if (j == i + 1) {
        edge_t1_.back() = t, edge_s1_.back() = s;
      } else {
        extra_.push_back({edge, t, s});
      }
    }
    i = j;
  }
  hits_.resize(edge_a_.size());
  hit_weights_.resize(edge_a_.size());
}

void SilhouetteRasterizer::rasterize(std::span<const Fixed2> v, BitMask* mask, PixelBox* box) {
  // Local restrict pointers: the int8 stores below may alias anything, so without them the
  // compiler reloads every vector's data pointer on every iteration.
  const std::size_t nt = triangles_.size();
  const Triangle* __restrict tris = triangles_.data();
  const Fixed2* __restrict vp = v.data();
  std::int8_t* __restrict front = front_.data();
  // Vertices behind the camera are rare: test for them once, not per triangle.
  bool any_invalid = false;
  for (const Fixed2& p : v) any_invalid |= p.x == kInvalid;
  if (!any_invalid) {
    for (std::size_t t = 0; t < nt; ++t) {
      const Triangle& tri = tris[t];
      const Fixed2 a = vp[tri[0]], b = vp[tri[1]], c = vp[tri[2]];
      const std::int64_t area = std::int64_t{b.x - a.x} * (c.y - a.y) -
                                std::int64_t{b.y - a.y} * (c.x - a.x);
      front[t] = static_cast<std::int8_t>(area < 0);
    }
  } else {
    for (std::size_t t = 0; t < nt; ++t) {
      const Triangle& tri = tris[t];
      const Fixed2 a = vp[tri[0]], b = vp[tri[1]], c = vp[tri[2]];
      // front_facing(): invalid vertices have x == kInvalid (the products are not used then;
      // in 64 bits they cannot overflow).
      const std::int64_t area = (std::int64_t{b.x} - a.x) * (std::int64_t{c.y} - a.y) -
                                (std::int64_t{b.y} - a.y) * (std::int64_t{c.x} - a.x);
      front[t] = static_cast<std::int8_t>((area < 0) & (a.x != kInvalid) & (b.x != kInvalid) &
                                          (c.x != kInvalid));
    }
  }
  // The edges to walk, each oriented downwards with the rows it crosses: silhouette edges
  // (exactly one side faces the camera: weight +-1; interior edges of two front faces cancel).
  const int height = mask->height();
  int row_lo = height, row_hi = -1;
  walks_.clear();
  auto add = [&](std::uint32_t ia, std::uint32_t ib, int w) {
    Fixed2 p = vp[ia], q = vp[ib];
    if (p.y == q.y) return;  // horizontal: crosses no row
    if (p.y > q.y) std::swap(p, q), w = -w;
    const int y_begin = std::max(ceil_div16(p.y), 0), y_end = std::min(ceil_div16(q.y), height);
    if (y_begin >= y_end) return;
    walks_.push_back({p, q, w, y_begin, y_end});
    row_lo = std::min(row_lo, y_begin);
    row_hi = std::max(row_hi, y_end - 1);
  };
  const std::size_t ne = edge_a_.size();
  const std::int32_t* __restrict t0 = edge_t0_.data();
  const std::int32_t* __restrict t1 = edge_t1_.data();
  const std::int8_t* __restrict s0 = edge_s0_.data();
  const std::int8_t* __restrict s1 = edge_s1_.data();
  const std::uint32_t* __restrict ea = edge_a_.data();
  const std::uint32_t* __restrict eb = edge_b_.data();
  // Compacted without a branch first (which edges are silhouette edges is unpredictable, and a
  // mispredicted branch per edge cost more than the test itself).
  std::uint32_t* __restrict hit = hits_.data();
  std::int8_t* __restrict hit_w = hit_weights_.data();
  std::size_t n = 0;
  for (std::size_t e = 0; e < ne; ++e) {
    const int w = s0[e] * front[t0[e]] + s1[e] * front[t1[e]];
    hit[n] = static_cast<std::uint32_t>(e);
    hit_w[n] = static_cast<std::int8_t>(w);
    n += w != 0;
  }
  for (std::size_t i = 0; i < n; ++i) add(ea[hit[i]], eb[hit[i]], hit_w[i]);
  for (const auto& [edge, t, s] : extra_) {
    if (front[static_cast<std::size_t>(t)]) {
      add(ea[static_cast<std::size_t>(edge)], eb[static_cast<std::size_t>(edge)], s);
    }
  }
  if (row_hi < row_lo) return;
  // The crossings go straight into their rows' buckets: the counts per row from the edges' row
  // spans (a difference array), then every edge walked once.
  const int rows = row_hi - row_lo + 1;
  row_count_.assign(static_cast<std::size_t>(rows) + 1, 0);  // first the counts' differences
  for (const EdgeWalk& e : walks_) {
    ++row_count_[static_cast<std::size_t>(e.y_begin - row_lo)];
    --row_count_[static_cast<std::size_t>(e.y_end - row_lo)];
  }
  std::int32_t count = 0, total = 0;  // then each row's start: row r is [row_count_[r], [r + 1])
  for (int r = 0; r < rows; ++r) {
    count += row_count_[r];
    row_count_[r] = total;
    total += count;
  }
  row_count_[rows] = total;
  row_start_.assign(row_count_.begin(), row_count_.end());  // each row's next free slot
  crossings_.resize(static_cast<std::size_t>(total));
  Crossing* cross = crossings_.data();
  std::int32_t* next = row_start_.data();
  for (const EdgeWalk& e : walks_) {
    const std::int32_t w = e.w;
    walk_edge(e.p, e.q, height, [&](int y, std::int32_t x) { cross[next[y - row_lo]++] = {x, w}; });
  }
  for (int r = 0; r < rows; ++r) {
    Crossing* first = crossings_.data() + row_count_[r];
    Crossing* last = crossings_.data() + row_count_[r + 1];
    for (Crossing* i = first + 1; i < last; ++i) {  // insertion sort: usually 2 to 6 entries
      const Crossing c = *i;
      Crossing* j = i;
      for (; j > first && (j - 1)->x > c.x; --j) *j = *(j - 1);
      *j = c;
    }
    int winding = 0;
    int start = 0;
    const int y = row_lo + r;
    for (Crossing* i = first; i < last; ++i) {
      const int before = winding;
      winding += i->w;
      if (before == 0 && winding != 0) {
        start = i->x;
      } else if (before != 0 && winding == 0) {
        fill_between(mask, box, y, start, i->x);
      }
    }
  }
}

}  // namespace fvv::track
