#include "sim/textures.h"

#include <algorithm>
#include <cmath>
#include <random>
#include <string>

#include <opencv2/imgproc.hpp>

namespace fvv::sim {
namespace {

using body::seg::kHead;
using body::seg::kLowerTrunk;
using body::seg::kPelvis;
using body::seg::kUpperTrunk;

cv::Scalar rgb(const cv::Vec3b& c) { return cv::Scalar(c[0], c[1], c[2]); }

// Multiplicative fabric grain / skin mottling: low-frequency blobs plus fine noise.
void add_grain(cv::Mat& img, std::mt19937_64& rng, double coarse, double fine) {
  cv::Mat small(img.rows / 16 + 1, img.cols / 16 + 1, CV_32F);
  cv::randn(small, 0, coarse);
  cv::Mat blobs;
  cv::resize(small, blobs, img.size(), 0, 0, cv::INTER_CUBIC);
  cv::Mat noise(img.size(), CV_32F);
  cv::theRNG().state = rng();
  cv::randn(noise, 0, fine);
  cv::Mat f;
  img.convertTo(f, CV_32FC3);
  std::vector<cv::Mat> ch;
  cv::split(f, ch);
  for (auto& c : ch) c = c.mul(1.0 + blobs + noise);
  cv::merge(ch, f);
  f.convertTo(img, CV_8UC3);
}

// u in [0, 1) around the bone from the actor's right towards the front: the front is u = 0.25,
// the actor's left 0.5, the back 0.75.
int col(const cv::Mat& m, double u) { return static_cast<int>(std::lround(u * m.cols)); }
int row(const cv::Mat& m, double v) { return static_cast<int>(std::lround((1.0 - v) * m.rows)); }

void put_centered(cv::Mat& img, const std::string& text, double u, double v, double scale,
                  const cv::Scalar& colour, int thickness) {
  int base = 0;
  const cv::Size sz = cv::getTextSize(text, cv::FONT_HERSHEY_DUPLEX, scale, thickness, &base);
  cv::putText(img, text, {col(img, u) - sz.width / 2, row(img, v) + sz.height / 2},
              cv::FONT_HERSHEY_DUPLEX, scale, colour, thickness, cv::LINE_AA);
}

cv::Mat shirt(const ActorLook& look, int w, int h, bool number, std::mt19937_64& rng) {
  cv::Mat img(h, w, CV_8UC3, rgb(look.shirt));
  // Horizontal stripes, and a darker side seam band.
  for (int y = 0; y < h; y += h / 8) {
    cv::rectangle(img, {0, y}, {w, y + h / 32}, rgb(look.shirt_stripe), cv::FILLED);
  }
  if (number) {
    const cv::Scalar white(245, 245, 240), shadow(20, 20, 30);
    for (double u : {0.25, 0.75}) {
      put_centered(img, std::to_string(look.number), u + 0.004, 0.52, h / 70.0, shadow, h / 28);
      put_centered(img, std::to_string(look.number), u, 0.53, h / 70.0, white, h / 30);
    }
  }
  add_grain(img, rng, 0.05, 0.04);
  return img;
}

cv::Mat trousers(const ActorLook& look, int w, int h, std::mt19937_64& rng) {
  cv::Mat img(h, w, CV_8UC3, rgb(look.trousers));
  // Denim twill: fine diagonal lines, and a lighter outer seam.
  for (int k = -h; k < w; k += 4) {
    cv::line(img, {k, h}, {k + h, 0}, rgb(look.trousers) * 1.18, 1, cv::LINE_AA);
  }
  cv::line(img, {col(img, 0.0), 0}, {col(img, 0.0), h}, cv::Scalar(150, 120, 60), 2);
  cv::line(img, {col(img, 0.5), 0}, {col(img, 0.5), h}, cv::Scalar(150, 120, 60), 2);
  add_grain(img, rng, 0.06, 0.05);
  return img;
}

cv::Mat skin(const ActorLook& look, int w, int h, std::mt19937_64& rng) {
  cv::Mat img(h, w, CV_8UC3, rgb(look.skin));
  add_grain(img, rng, 0.04, 0.015);
  return img;
}

cv::Mat head(const ActorLook& look, int w, int h, std::mt19937_64& rng) {
  cv::Mat img = skin(look, w, h, rng);
  // Hair: the crown, and down the back of the head.
  cv::rectangle(img, {0, 0}, {w, row(img, 0.78)}, rgb(look.hair), cv::FILLED);
  cv::rectangle(img, {col(img, 0.42), 0}, {col(img, 1.0), row(img, 0.5)}, rgb(look.hair), cv::FILLED);
  cv::rectangle(img, {0, 0}, {col(img, 0.08), row(img, 0.5)}, rgb(look.hair), cv::FILLED);
  // Face, centred at u = 0.25 (front). Eyes at 0.165 m above the neck joint, mouth at 0.115.
  const double fu = 0.25;
  const double eye_v = 0.635, brow_v = 0.69, mouth_v = 0.455, nose_v = 0.56;
  for (double du : {-0.055, 0.055}) {
    const cv::Point c(col(img, fu + du), row(img, eye_v));
    cv::ellipse(img, c, {w / 45, h / 60}, 0, 0, 360, cv::Scalar(245, 245, 240), cv::FILLED,
                cv::LINE_AA);
    cv::circle(img, c, h / 80, cv::Scalar(70, 50, 30), cv::FILLED, cv::LINE_AA);
    cv::circle(img, c, h / 200 + 1, cv::Scalar(10, 10, 10), cv::FILLED, cv::LINE_AA);
    cv::line(img, {c.x - w / 40, row(img, brow_v)}, {c.x + w / 40, row(img, brow_v) - 2},
             rgb(look.hair), h / 90 + 1, cv::LINE_AA);
  }
  cv::line(img, {col(img, fu), row(img, eye_v - 0.02)}, {col(img, fu), row(img, nose_v)},
           rgb(look.skin) * 0.8, 2, cv::LINE_AA);
  cv::ellipse(img, {col(img, fu), row(img, mouth_v)}, {w / 30, h / 90}, 0, 0, 180,
              cv::Scalar(150, 60, 60), h / 80 + 1, cv::LINE_AA);
  // Ears (u = 0 and 0.5) a little darker.
  for (double u : {0.0, 0.5}) {
    cv::ellipse(img, {col(img, u), row(img, 0.6)}, {w / 50, h / 18}, 0, 0, 360,
                rgb(look.skin) * 0.85, cv::FILLED, cv::LINE_AA);
  }
  return img;
}

}  // namespace

ActorLook ActorLook::from_seed(uint64_t seed) {
  std::mt19937_64 rng(seed * 0x9E3779B97F4A7C15ULL + 7);
  ActorLook look;
  const std::array<cv::Vec3b, 5> shirts = {cv::Vec3b{40, 92, 170}, cv::Vec3b{170, 40, 48},
                                           cv::Vec3b{40, 130, 70}, cv::Vec3b{200, 150, 30},
                                           cv::Vec3b{110, 50, 140}};
  const std::array<cv::Vec3b, 4> skins = {cv::Vec3b{224, 180, 150}, cv::Vec3b{196, 148, 118},
                                          cv::Vec3b{150, 105, 75}, cv::Vec3b{100, 68, 48}};
  look.shirt = shirts[rng() % shirts.size()];
  look.skin = skins[rng() % skins.size()];
  look.number = static_cast<int>(rng() % 89) + 10;
  return look;
}

std::array<cv::Mat, body::kNumSegments> make_actor_textures(const ActorLook& look, uint64_t seed) {
  std::mt19937_64 rng(seed);
  std::array<cv::Mat, body::kNumSegments> tex;
  tex[kPelvis] = trousers(look, 512, 256, rng);
  // A belt at the top of the pelvis.
  cv::rectangle(tex[kPelvis], {0, 0}, {512, 256 / 6}, cv::Scalar(35, 25, 20), cv::FILLED);
  tex[kLowerTrunk] = shirt(look, 512, 256, false, rng);
  tex[kUpperTrunk] = shirt(look, 512, 256, true, rng);
  tex[kHead] = head(look, 512, 256, rng);
  // Neck skin below the chin on the head segment is already skin-coloured.
  for (int side = 0; side < 2; ++side) {
    const int o = side * 3;
    // Short sleeves over the upper half of the upper arm.
    cv::Mat arm = skin(look, 256, 256, rng);
    cv::Mat sleeve = shirt(look, 256, 256, false, rng);
    sleeve(cv::Rect(0, 0, 256, 140)).copyTo(arm(cv::Rect(0, 0, 256, 140)));
    tex[body::seg::kLUpperArm + o] = arm;
    tex[body::seg::kLForearm + o] = skin(look, 256, 256, rng);
    cv::Mat hand = skin(look, 256, 256, rng);
    // Knuckle creases and nails towards the finger tips.
    for (double v : {0.55, 0.75}) {
      cv::line(hand, {0, row(hand, v)}, {256, row(hand, v)}, rgb(look.skin) * 0.85, 2, cv::LINE_AA);
    }
    tex[body::seg::kLHand + o] = hand;
  }
  for (int side = 0; side < 2; ++side) {
    const int o = side * 3;
    tex[body::seg::kLThigh + o] = trousers(look, 256, 256, rng);
    tex[body::seg::kLShank + o] = trousers(look, 256, 256, rng);
    cv::Mat shoe(256, 256, CV_8UC3, rgb(look.shoes));
    // White sole band along the bottom (cross axis 1 of the foot is up-down: u 0.75 is the sole).
    cv::rectangle(shoe, {col(shoe, 0.62), 0}, {col(shoe, 0.88), 256}, cv::Scalar(230, 230, 225),
                  cv::FILLED);
    // Laces on top (u = 0.25) near the ankle.
    for (double v = 0.1; v < 0.55; v += 0.08) {
      cv::line(shoe, {col(shoe, 0.2), row(shoe, v)}, {col(shoe, 0.3), row(shoe, v + 0.03)},
               cv::Scalar(240, 240, 240), 2, cv::LINE_AA);
    }
    add_grain(shoe, rng, 0.05, 0.03);
    tex[body::seg::kLFoot + o] = shoe;
  }
  return tex;
}

cv::Mat make_floor_texture(uint64_t seed) {
  std::mt19937_64 rng(seed + 101);
  cv::Mat img(1024, 1024, CV_8UC3, cv::Scalar(118, 116, 112));
  // Vinyl seams every 256 px, scuffs.
  for (int k = 0; k <= 1024; k += 256) {
    cv::line(img, {k, 0}, {k, 1024}, cv::Scalar(85, 84, 82), 3);
  }
  std::uniform_int_distribution<int> p(0, 1023), r(4, 30);
  for (int i = 0; i < 60; ++i) {
    const cv::Point a(p(rng), p(rng));
    cv::ellipse(img, a, {r(rng), r(rng) / 3 + 1}, p(rng) % 180, 0, 360, cv::Scalar(100, 98, 95),
                cv::FILLED, cv::LINE_AA);
  }
  // Gaffer-tape marks of the capture area.
  cv::line(img, {480, 512}, {544, 512}, cv::Scalar(210, 200, 60), 6);
  cv::line(img, {512, 480}, {512, 544}, cv::Scalar(210, 200, 60), 6);
  add_grain(img, rng, 0.05, 0.04);
  return img;
}

cv::Mat make_wall_texture(uint64_t seed) {
  std::mt19937_64 rng(seed + 202);
  cv::Mat img(512, 1024, CV_8UC3);
  // A matte green-grey backdrop with soft vertical folds.
  for (int x = 0; x < img.cols; ++x) {
    const double fold = 0.08 * std::sin(x * 0.05) + 0.05 * std::sin(x * 0.013 + 1.0);
    const cv::Scalar c = cv::Scalar(92, 112, 98) * (1.0 + fold);
    cv::line(img, {x, 0}, {x, img.rows}, c);
  }
  add_grain(img, rng, 0.03, 0.03);
  return img;
}

cv::Mat make_chessboard_texture(int cols, int rows, int px) {
  cv::Mat img((rows + 2) * px, (cols + 2) * px, CV_8UC3, cv::Scalar(250, 250, 250));
  for (int r = 0; r < rows; ++r) {
    for (int c = 0; c < cols; ++c) {
      if ((r + c) % 2 == 0) {
        cv::rectangle(img, {(c + 1) * px, (r + 1) * px}, {(c + 2) * px - 1, (r + 2) * px - 1},
                      cv::Scalar(15, 15, 15), cv::FILLED);
      }
    }
  }
  return img;
}

}  // namespace fvv::sim
