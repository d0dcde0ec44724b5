// The tracker's anatomical elbow limit (arm_twist_valid) against poses that real arms take: the
// built-in walk's ground-truth motion and the model's own rest and initialization poses.
#include <gtest/gtest.h>

#include <cmath>

#include "core/body_model.h"
#include "core/builtin_motion.h"
#include "processor/track/tracker.h"

namespace fvv::track {
namespace {

using body::BodyModel;
using body::Pose;

Pose with_swivel_turned(Pose pose, int limb) {
  pose[BodyModel::limb_param_offset(limb) + 3] += M_PI;
  return pose;
}

// Catches: a limit that rejects arms as they really are (the tracker would freeze such an arm:
// every candidate around it invalid), and a twist that cannot see an elbow bent backwards (the
// swivel turned by pi with the wrist in place, which the silhouettes of a nearly straight arm
// barely tell apart: 007_01's right elbow, 118-138 mm off for frames 55-59).
TEST(ArmTwistTest, TrueArmsPassAndBackwardElbowsFail) {
  const BodyModel model = BodyModel::generic();
  for (int limb : {body::limb::kLArm, body::limb::kRArm}) {
    double swing = 0;
    EXPECT_NEAR(arm_twist_deg(model, model.rest_pose(), limb, &swing), 0.0, 1e-6);
    EXPECT_TRUE(arm_twist_valid(model, model.rest_pose(), limb));
    EXPECT_TRUE(arm_twist_valid(model, model.initialization_pose(), limb));
  }
  body::BuiltinMotionOptions o;
  o.fps = 15;
  o.seconds = 4;
  const std::vector<Pose> walk = body::builtin_walk(model, o);
  ASSERT_GT(walk.size(), 50u);
  int flipped_tested = 0;
  for (std::size_t k = 0; k < walk.size(); ++k) {
    for (int limb : {body::limb::kLArm, body::limb::kRArm}) {
      double swing = 0;
      const double twist = arm_twist_deg(model, walk[k], limb, &swing);
      EXPECT_TRUE(arm_twist_valid(model, walk[k], limb))
          << "frame " << k << " limb " << limb << ": twist " << twist << ", swing " << swing;
      // Turned by pi about the shoulder-wrist axis, the arm's twist is about 180 degrees off.
      const Pose turned = with_swivel_turned(walk[k], limb);
      double turned_swing = 0;
      const double turned_twist = arm_twist_deg(model, turned, limb, &turned_swing);
      if (turned_swing < 45) {
        ++flipped_tested;
        EXPECT_FALSE(arm_twist_valid(model, turned, limb))
            << "frame " << k << " limb " << limb << ": twist " << turned_twist;
        EXPECT_GT(std::abs(std::remainder(turned_twist - twist, 360.0)), 150.0);
      }
    }
  }
  // The walk's arms hang: most flipped arms are within 45 degrees of hanging down and tested.
  EXPECT_GT(flipped_tested, static_cast<int>(walk.size()));
}

}  // namespace
}  // namespace fvv::track
