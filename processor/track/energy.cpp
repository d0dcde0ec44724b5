#include "processor/track/energy.h"

#include <algorithm>
#include <bit>
#include <cmath>
#include <cstring>

namespace fvv::track {
namespace {

bool same_transform(const body::RigidTransform& a, const body::RigidTransform& b) {
  return a.R == b.R && a.t == b.t;
}

bool box_empty(const PixelBox& b) { return b.x0 >= b.x1 || b.y0 >= b.y1; }

PixelBox box_union(const PixelBox& a, const PixelBox& b) {
  if (box_empty(a)) return b;
  if (box_empty(b)) return a;
  return {std::min(a.x0, b.x0), std::min(a.y0, b.y0), std::max(a.x1, b.x1), std::max(a.y1, b.y1)};
}

// Word columns [w0, w1) that hold pixels [x0, x1).
int word_begin(const PixelBox& b) { return b.x0 >> 6; }
int word_end(const PixelBox& b) { return ((b.x1 - 1) >> 6) + 1; }

std::int64_t xor_count_box(const BitMask& a, const BitMask& b, const PixelBox& box) {
  const int w0 = word_begin(box), w1 = word_end(box);
  std::int64_t n = 0;
  for (int y = box.y0; y < box.y1; ++y) {
    const std::uint64_t* ra = a.row(y);
    const std::uint64_t* rb = b.row(y);
    for (int w = w0; w < w1; ++w) n += std::popcount(ra[w] ^ rb[w]);
  }
  return n;
}

void clear_box(BitMask* m, const PixelBox& box) {
  if (box_empty(box)) return;
  const int w0 = word_begin(box), w1 = word_end(box);
  for (int y = box.y0; y < box.y1; ++y) {
    std::memset(m->row(y) + w0, 0, static_cast<std::size_t>(w1 - w0) * sizeof(std::uint64_t));
  }
}

}  // namespace

Energy::Energy(const body::BodyModel* model, std::vector<Camera> cameras, int level)
    : model_(model), cameras_(std::move(cameras)), level_(level), projected_(model, &cameras_, level) {
  FVV_CHECK(model_ != nullptr && !cameras_.empty() && level_ >= 0 && level_ <= 4);
}

Status Energy::reduce_silhouettes(std::span<const BitMask> masks, std::vector<BitMask>* out) const {
  if (masks.size() != cameras_.size()) {
    return make_error(ErrorCode::kInvalidArgument, "energy: {} silhouettes for {} cameras",
                      masks.size(), cameras_.size());
  }
  out->resize(masks.size());
  for (std::size_t i = 0; i < masks.size(); ++i) {
    if (masks[i].width() != cameras_[i].width() || masks[i].height() != cameras_[i].height()) {
      return make_error(ErrorCode::kInvalidArgument,
                        "energy: silhouette of camera {} is {}x{}, the camera is {}x{}",
                        cameras_[i].id(), masks[i].width(), masks[i].height(),
                        cameras_[i].width(), cameras_[i].height());
    }
    BitMask m = masks[i];
    for (int l = 0; l < level_; ++l) m = m.downsample2();
    (*out)[i] = std::move(m);
  }
  return {};
}

ProjectedModel::ProjectedModel(const body::BodyModel* model, const std::vector<Camera>* cameras,
                               int level)
    : model_(model), cameras_(cameras), level_(level), fixed_(cameras->size()) {
  for (int s = 0; s < body::kNumSegments; ++s) {
    offset_[s + 1] = offset_[s] + model_->segment_mesh(s).vertices.size();
  }
  for (auto& f : fixed_) f.resize(offset_.back());
}

std::bitset<body::kNumSegments> ProjectedModel::update(const body::Pose& pose) {
  body::SegmentTransforms next;
  model_->segment_transforms(pose, &next);
  std::bitset<body::kNumSegments> moved;
  for (int s = 0; s < body::kNumSegments; ++s) {
    if (valid_[s] && same_transform(next[s], transforms_[s])) continue;
    moved[s] = true;
    const body::Mesh& mesh = model_->segment_mesh(s);
    const Eigen::Matrix3f R = next[s].R.cast<float>();
    const Eigen::Vector3f t = next[s].t.cast<float>();
    world_.resize(mesh.vertices.size());
    for (std::size_t i = 0; i < mesh.vertices.size(); ++i) world_[i] = R * mesh.vertices[i] + t;
    for (std::size_t v = 0; v < cameras_->size(); ++v) {
      const std::span<Fixed2> out = std::span(fixed_[v]).subspan(offset_[s], mesh.vertices.size());
      project_fixed((*cameras_)[v], level_, world_, &scratch_px_, &scratch_depth_, out);
      if (snap_ > 1) {
        for (Fixed2& p : out) {
          if (!p.valid()) continue;
          p.x = static_cast<std::int32_t>(std::lround(static_cast<double>(p.x) / snap_)) * snap_;
          p.y = static_cast<std::int32_t>(std::lround(static_cast<double>(p.y) / snap_)) * snap_;
        }
      }
    }
  }
  transforms_ = next;
  valid_.set();
  return moved;
}

std::span<const Fixed2> ProjectedModel::vertices(int view, int segment) const {
  return std::span(fixed_[static_cast<std::size_t>(view)])
      .subspan(offset_[segment], offset_[segment + 1] - offset_[segment]);
}

CpuEnergy::CpuEnergy(const body::BodyModel* model, std::vector<Camera> cameras, int level,
                     const CpuEnergyOptions& options)
    : Energy(model, std::move(cameras), level),
      options_(options),
      views_(cameras_.size()),
      view_energy_(cameras_.size(), 0) {
  for (int s = 0; s < body::kNumSegments; ++s) {
    const body::Mesh& mesh = model_->segment_mesh(s);
    rasterizers_[s] = SilhouetteRasterizer(mesh.triangles, static_cast<int>(mesh.vertices.size()));
  }
  for (std::size_t v = 0; v < views_.size(); ++v) {
    const int w = level_size(cameras_[v].width(), level_);
    const int h = level_size(cameras_[v].height(), level_);
    views_[v].image = BitMask(w, h);
    views_[v].model = BitMask(w, h);
    for (auto& p : views_[v].plane) p = BitMask(w, h);
  }
}

Status CpuEnergy::set_silhouettes(std::span<const BitMask> masks) {
  std::vector<BitMask> reduced;
  if (Status s = reduce_silhouettes(masks, &reduced); !s.ok()) return s;
  for (std::size_t v = 0; v < views_.size(); ++v) {
    views_[v].image = std::move(reduced[v]);
    view_energy_[v] = static_cast<std::int64_t>(xor_count(views_[v].image, views_[v].model));
  }
  return {};
}

void CpuEnergy::update_view(int v, std::bitset<body::kNumSegments> moved) {
  View& view = views_[static_cast<std::size_t>(v)];
  PixelBox region{};
  for (int s = 0; s < body::kNumSegments; ++s) {
    if (!moved[s]) continue;
    region = box_union(region, view.box[s]);
    clear_box(&view.plane[s], view.box[s]);
    view.box[s] = PixelBox{};
    rasterizers_[s].rasterize(projected_.vertices(v, s), &view.plane[s], &view.box[s]);
    region = box_union(region, view.box[s]);
  }
  if (box_empty(region)) return;
  const std::int64_t before = xor_count_box(view.model, view.image, region);
  clear_box(&view.model, region);
  const int w0 = word_begin(region), w1 = word_end(region);
  for (int s = 0; s < body::kNumSegments; ++s) {
    const PixelBox& b = view.box[s];
    const int y0 = std::max(b.y0, region.y0), y1 = std::min(b.y1, region.y1);
    if (box_empty(b) || y0 >= y1) continue;
    // Whole words were cleared, so a segment counts when it shares a word column, not a pixel.
    const int u0 = std::max(word_begin(b), w0), u1 = std::min(word_end(b), w1);
    if (u0 >= u1) continue;
    for (int y = y0; y < y1; ++y) {
      std::uint64_t* out = view.model.row(y);
      const std::uint64_t* in = view.plane[s].row(y);
      for (int w = u0; w < u1; ++w) out[w] |= in[w];
    }
  }
  const std::int64_t after = xor_count_box(view.model, view.image, region);
  view_energy_[static_cast<std::size_t>(v)] += after - before;
}

std::int64_t CpuEnergy::evaluate(const body::Pose& pose) {
  std::bitset<body::kNumSegments> moved = projected_.update(pose);
  if (!options_.incremental) moved.set();
  std::int64_t sum = 0;
  for (int v = 0; v < views(); ++v) {
    if (moved.any()) update_view(v, moved);
    sum += view_energy_[static_cast<std::size_t>(v)];
  }
  return sum;
}

Status CpuEnergy::model_silhouettes(std::vector<BitMask>* out) {
  out->clear();
  for (const View& v : views_) out->push_back(v.model);
  return {};
}

NaiveEnergy::NaiveEnergy(const body::BodyModel* model, std::vector<Camera> cameras, int level)
    : Energy(model, std::move(cameras), level),
      view_energy_(cameras_.size(), 0) {
  for (const Camera& c : cameras_) {
    images_.emplace_back(level_size(c.width(), level_), level_size(c.height(), level_));
    models_.emplace_back(level_size(c.width(), level_), level_size(c.height(), level_));
  }
}

Status NaiveEnergy::set_silhouettes(std::span<const BitMask> masks) {
  return reduce_silhouettes(masks, &images_);
}

std::int64_t NaiveEnergy::evaluate(const body::Pose& pose) {
  projected_.invalidate();
  projected_.update(pose);
  std::int64_t sum = 0;
  for (int v = 0; v < views(); ++v) {
    BitMask& m = models_[static_cast<std::size_t>(v)];
    m.clear();
    PixelBox box{};
    for (int s = 0; s < body::kNumSegments; ++s) {
      const std::span<const Fixed2> p = projected_.vertices(v, s);
      for (const Triangle& t : model_->segment_mesh(s).triangles) {
        if (front_facing(p[t[0]], p[t[1]], p[t[2]])) {
          rasterize_triangle(p[t[0]], p[t[1]], p[t[2]], &m, &box);
        }
      }
    }
    view_energy_[static_cast<std::size_t>(v)] =
        static_cast<std::int64_t>(xor_count(m, images_[static_cast<std::size_t>(v)]));
    sum += view_energy_[static_cast<std::size_t>(v)];
  }
  return sum;
}

Status NaiveEnergy::model_silhouettes(std::vector<BitMask>* out) {
  *out = models_;
  return {};
}

}  // namespace fvv::track
