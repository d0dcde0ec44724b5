#include "sim/rig.h"

#include <gtest/gtest.h>

#include "core/body_model.h"
#include "sim/sensor.h"

namespace fvv::sim {
namespace {

// Catches: a camera ring that does not see the actor: every vertex of the generic model standing
// anywhere within 0.7 m of the centre, arms out, must project inside every camera's image.
TEST(Rig, EveryCameraSeesTheWholeCaptureVolume) {
  auto rig = make_ring_rig({});
  ASSERT_TRUE(rig.ok()) << rig.error().message;
  ASSERT_EQ(rig->cameras.size(), 8u);
  const body::BodyModel model = body::BodyModel::generic({0.35});
  for (int k = 0; k <= 8; ++k) {
    {
      const double x = k == 8 ? 0.0 : 0.7 * std::cos(k * M_PI / 4);
      const double y = k == 8 ? 0.0 : 0.7 * std::sin(k * M_PI / 4);
      body::Pose pose = model.initialization_pose();
      pose[body::param::kRootTx] = x;
      pose[body::param::kRootTy] = y;
      const body::Mesh mesh = model.posed_mesh(pose);
      for (const Camera& cam : rig->cameras) {
        int outside = 0;
        for (const auto& v : mesh.vertices) {
          const auto px = cam.project(v.cast<double>());
          if (!px || !cam.in_image(*px)) ++outside;
        }
        EXPECT_EQ(outside, 0) << cam.id() << " at (" << x << ", " << y << ")";
      }
    }
  }
}

// Catches: cameras bunched up or not convergent: optical axes must pass within 0.2 m of the
// volume's centre line and neighbouring cameras be 45 +- 8 degrees apart.
TEST(Rig, CamerasAreOnARingAndConvergent) {
  auto rig = make_ring_rig({8, 320, 240, 3.6, 1.25, 2.05, 0.9, 50, -0.12, 5});
  ASSERT_TRUE(rig.ok());
  for (size_t i = 0; i < rig->cameras.size(); ++i) {
    const Camera& c = rig->cameras[i];
    const Eigen::Vector3d o = c.center(), d = c.optical_axis();
    const double s = (Eigen::Vector3d(0, 0, 0.9) - o).dot(d);
    EXPECT_LT((o + s * d - Eigen::Vector3d(0, 0, 0.9)).norm(), 0.2) << c.id();
    const Camera& n = rig->cameras[(i + 1) % rig->cameras.size()];
    const double a = std::atan2(o.y(), o.x()), b = std::atan2(n.center().y(), n.center().x());
    const double gap = std::remainder(b - a, 2 * M_PI) * 180 / M_PI;
    EXPECT_NEAR(gap, 45, 8) << c.id();
  }
  EXPECT_FALSE(make_ring_rig({0}).ok());
  EXPECT_FALSE(make_ring_rig({8, 4, 4}).ok());
}

// Catches: a sensor model whose colour response cannot be undone by the gains it reports (colour
// calibration is tested against correction_gains()).
TEST(Sensor, CorrectionGainsUndoTheResponse) {
  for (int cam = 0; cam < 8; ++cam) {
    const SensorResponse r = SensorResponse::from_seed(3, cam);
    const Eigen::Vector3d g = r.correction_gains();
    for (int c = 0; c < 3; ++c) EXPECT_NEAR(g[c] * r.exposure * r.white_balance[c], 1.0, 1e-12);
  }
  cv::Mat grey(48, 64, CV_32FC3, cv::Scalar(0.2, 0.2, 0.2));
  SensorOptions o;
  o.vignetting = 0;
  const Image img = expose(grey, SensorResponse{}, o, 1);
  ASSERT_EQ(img.format, PixelFormat::kRgb8);
  double mean = 0;
  for (uint8_t b : img.data) mean += b;
  mean /= img.data.size();
  EXPECT_NEAR(mean, 124.0, 1.5);  // sRGB(0.2) = 0.4845 * 255
  o.bayer = true;
  EXPECT_EQ(expose(grey, SensorResponse{}, o, 1).format, PixelFormat::kBayerRggb8);
}

}  // namespace
}  // namespace fvv::sim
