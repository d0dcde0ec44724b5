// RAII objects, programs and framebuffer readback: the plumbing every renderer stands on.
#include "core/gl/objects.h"

#include <gtest/gtest.h>

#include <array>
#include <numeric>
#include <string>
#include <vector>

#include "core/gl/camera_projection.h"
#include "core/gl/framebuffer.h"
#include "core/gl/gl_test_util.h"
#include "core/gl/program.h"

namespace fvv::gl {
namespace {

using testing::GlTest;

class ObjectsTest : public GlTest {};

// A full-screen triangle; the fragment shader decides what to write.
constexpr const char* kFullScreenVertex = R"glsl(#version 450 core
void main() {
  vec2 p = vec2(float((gl_VertexID & 1) << 2) - 1.0, float((gl_VertexID & 2) << 1) - 1.0);
  gl_Position = vec4(p, 0.0, 1.0);
}
)glsl";

// Catches: a readback that flips rows (GL's bottom-up order), swaps x and y, is off by half a
// pixel or ignores the pack alignment (a 7-pixel-wide RGB row is 21 bytes, not 24). A point is
// drawn through clip_from_world at the world point that Camera::project() puts on pixel
// (x = 3, y = 1), and must read back there, alone, in every readback format.
TEST_F(ObjectsTest, PixelDrawnAtImage3_1ReadsBackThere) {
  const int w = 7, h = 5;
  Intrinsics k{6.0, 6.5, 3.1, 1.9};
  auto camera = Camera::create("c", w, h, k, Distortion::none(), Eigen::Matrix3d::Identity(),
                               Eigen::Vector3d(0.1, -0.2, 0.0));
  ASSERT_TRUE(camera.ok()) << camera.error().message;
  const auto ray = camera->back_project({3.0, 1.0});
  ASSERT_TRUE(ray);
  const Eigen::Vector3d x_world = ray->at(2.0);
  const auto pixel = camera->project(x_world);
  ASSERT_TRUE(pixel);
  ASSERT_NEAR(pixel->x(), 3.0, 1e-9);
  ASSERT_NEAR(pixel->y(), 1.0, 1e-9);

  const Eigen::Matrix4f m = clip_from_world(*camera, 0.1, 10.0).cast<float>();
  const std::string vertex = R"glsl(#version 450 core
uniform mat4 u_clip_from_world;
uniform vec3 u_point;
void main() { gl_Position = u_clip_from_world * vec4(u_point, 1.0); gl_PointSize = 1.0; }
)glsl";
  const std::string fragment = R"glsl(#version 450 core
layout(location = 0) out vec4 colour;
layout(location = 1) out float mask;
void main() { colour = vec4(1.0, 0.5, 0.25, 1.0); mask = 1.0; }
)glsl";
  auto program = Program::create("point", vertex, fragment);
  ASSERT_TRUE(program.ok()) << program.error().message;
  auto fb = Framebuffer::create(
      {w, h, {ColorFormat::kRgba8, ColorFormat::kR8}, DepthFormat::kDepth24Stencil8});
  ASSERT_TRUE(fb.ok()) << fb.error().message;
  auto vao = VertexArray::create();
  ASSERT_TRUE(vao.ok());
  fb->bind();
  fb->clear_color(0, Eigen::Vector4f::Zero());
  fb->clear_color(1, Eigen::Vector4f::Zero());
  program->set(*program->require_uniform("u_clip_from_world"), m);
  program->set(*program->require_uniform("u_point"), Eigen::Vector3f(x_world.cast<float>()));
  program->use();
  vao->bind();
  glDisable(GL_DEPTH_TEST);
  glDrawArrays(GL_POINTS, 0, 1);

  auto rgb = fb->read_rgb8(0);
  ASSERT_TRUE(rgb.ok()) << rgb.error().message;
  ASSERT_EQ(rgb->stride, 3 * w);
  auto mono = fb->read_mono8(1);
  ASSERT_TRUE(mono.ok()) << mono.error().message;
  auto mat = fb->read_mat(0);
  ASSERT_TRUE(mat.ok()) << mat.error().message;
  BitMask mask;
  ASSERT_TRUE(fb->read_mask(1, &mask).ok());
  for (int y = 0; y < h; ++y) {
    for (int x = 0; x < w; ++x) {
      const bool on = x == 3 && y == 1;
      SCOPED_TRACE(::testing::Message() << "pixel " << x << "," << y);
      EXPECT_EQ(rgb->row(y)[3 * x + 0], on ? 255 : 0);
      EXPECT_EQ(rgb->row(y)[3 * x + 1], on ? 128 : 0);
      EXPECT_EQ(rgb->row(y)[3 * x + 2], on ? 64 : 0);
      EXPECT_EQ(mono->row(y)[x], on ? 255 : 0);
      EXPECT_EQ(mat->at<cv::Vec4b>(y, x)[0], on ? 255 : 0);
      EXPECT_EQ(mask.get(x, y), on);
    }
  }
  EXPECT_EQ(mask.count(), 1u);
}

// Catches: a readback whose row order disagrees with GL's window y (the convention that window
// row y is image row y), independently of any projection: a scissored clear of window pixel
// (3, 1) must come back at image (3, 1), also for R32F and the stencil.
TEST_F(ObjectsTest, ScissoredClearOfWindowPixelReadsBackAtTheSameImagePixel) {
  auto fb = Framebuffer::create({6, 4, {ColorFormat::kR32f}, DepthFormat::kDepth24Stencil8});
  ASSERT_TRUE(fb.ok()) << fb.error().message;
  fb->bind();
  fb->clear_color(0, Eigen::Vector4f::Zero());
  fb->clear_depth_stencil(1.0f, 0);
  glEnable(GL_SCISSOR_TEST);
  glScissor(3, 1, 1, 1);
  fb->clear_color(0, Eigen::Vector4f(2.5f, 0.0f, 0.0f, 0.0f));
  fb->clear_depth_stencil(1.0f, 0x81);
  glDisable(GL_SCISSOR_TEST);
  auto mat = fb->read_mat(0);
  ASSERT_TRUE(mat.ok()) << mat.error().message;
  ASSERT_EQ(mat->type(), CV_32FC1);
  BitMask stencil, high_bit_only;
  ASSERT_TRUE(fb->read_stencil_mask(&stencil).ok());
  ASSERT_TRUE(fb->read_stencil_mask(&high_bit_only, 0x80).ok());
  for (int y = 0; y < 4; ++y) {
    for (int x = 0; x < 6; ++x) {
      const bool on = x == 3 && y == 1;
      EXPECT_EQ(mat->at<float>(y, x), on ? 2.5f : 0.0f) << x << "," << y;
      EXPECT_EQ(stencil.get(x, y), on) << x << "," << y;
    }
  }
  EXPECT_EQ(high_bit_only.count(), 1u);
  EXPECT_FALSE(fb->read_rgb8(0).ok());            // R32F is not RGBA8
  EXPECT_FALSE(fb->read_mask(1, &stencil).ok());  // no attachment 1
}

// Catches: compile errors that hide the driver's log or the offending line (the only clue a
// shader author gets), and link errors without the log.
TEST_F(ObjectsTest, ShaderCompileErrorIncludesTheLogAndTheLine) {
  const std::string fragment =
      "#version 450 core\n"
      "layout(location = 0) out vec4 colour;\n"
      "void main() {\n"
      "  colour = vec4(undeclared_thing, 1.0);\n"
      "}\n";
  auto program = Program::create("broken", kFullScreenVertex, fragment);
  ASSERT_FALSE(program.ok());
  const std::string& message = program.error().message;
  EXPECT_EQ(program.error().code, ErrorCode::kInvalidArgument);
  EXPECT_NE(message.find("program 'broken': fragment shader failed to compile"), std::string::npos)
      << message;
  EXPECT_NE(message.find("undeclared_thing"), std::string::npos) << message;  // the log
  EXPECT_NE(message.find("error"), std::string::npos) << message;
  EXPECT_NE(message.find("line 4:   colour = vec4(undeclared_thing, 1.0);"), std::string::npos)
      << message;

  const std::string needs_input =
      "#version 450 core\n"
      "in vec3 never_written;\n"
      "layout(location = 0) out vec4 colour;\n"
      "void main() { colour = vec4(never_written, 1.0); }\n";
  const std::string vertex_with_mismatch =
      "#version 450 core\n"
      "out vec2 never_written;\n"
      "void main() { never_written = vec2(0.0); gl_Position = vec4(0.0); }\n";
  auto unlinked = Program::create("mismatch", vertex_with_mismatch, needs_input);
  ASSERT_FALSE(unlinked.ok());
  EXPECT_NE(unlinked.error().message.find("program 'mismatch': link failed:\n"), std::string::npos)
      << unlinked.error().message;
  EXPECT_NE(unlinked.error().message.find("never_written"), std::string::npos)
      << unlinked.error().message;
  EXPECT_TRUE(context().take_debug_messages().size() < 100u);  // compile notes are fine
}

// Catches: log parsing that misses a driver's format.
TEST(QuoteLogLinesTest, UnderstandsMesaNvidiaAndOtherFormats) {
  const std::string source = "a\nb\nc\nd";
  EXPECT_EQ(quote_log_lines("0:2(5): error: x", source), "line 2: b");
  EXPECT_EQ(quote_log_lines("0(3) : error C1008: y", source), "line 3: c");
  EXPECT_EQ(quote_log_lines("ERROR: 0:4: 'z' : undeclared", source), "line 4: d");
  EXPECT_EQ(quote_log_lines("0:2(5): error: x\n0:2(9): error: again\n0:9(1): beyond", source),
            "line 2: b");
  EXPECT_EQ(quote_log_lines("no line numbers", source), "");
}

// Catches: buffer bounds not checked (a write past the end corrupts driver memory) and
// write/read not round-tripping.
TEST_F(ObjectsTest, BufferWritesReadsAndChecksBounds) {
  std::vector<float> data(16);
  std::iota(data.begin(), data.end(), 0.0f);
  auto buffer = Buffer::create(std::span<const float>(data));
  ASSERT_TRUE(buffer.ok()) << buffer.error().message;
  EXPECT_EQ(buffer->size(), 64u);
  const std::array<float, 2> patch = {100.0f, 200.0f};
  ASSERT_TRUE(buffer->write(8, std::span<const float>(patch)).ok());
  std::vector<float> back(16);
  ASSERT_TRUE(buffer->read(0, std::as_writable_bytes(std::span(back))).ok());
  EXPECT_EQ(back[1], 1.0f);
  EXPECT_EQ(back[2], 100.0f);
  EXPECT_EQ(back[3], 200.0f);
  EXPECT_EQ(back[4], 4.0f);
  const Status past_end = buffer->write(60, std::span<const float>(patch));
  ASSERT_FALSE(past_end.ok());
  EXPECT_EQ(past_end.error().code, ErrorCode::kOutOfRange);
  EXPECT_FALSE(Buffer::create(0).ok());
  auto immutable = Buffer::create(16, nullptr, 0);
  ASSERT_TRUE(immutable.ok());
  EXPECT_FALSE(immutable->write(0, std::span<const float>(patch)).ok());

  // Moving transfers the name; the moved-from object owns nothing.
  const GLuint id = buffer->id();
  Buffer moved = std::move(*buffer);
  EXPECT_EQ(moved.id(), id);
  EXPECT_EQ(buffer->id(), 0u);  // NOLINT(bugprone-use-after-move): checking the moved-from state
  EXPECT_TRUE(glIsBuffer(id));
}

// Catches: a texture upload that flips rows, ignores an image's stride or an odd width's
// unpack alignment. Texels are fetched at gl_FragCoord into a framebuffer of the same size and
// must read back as the uploaded image, for Texture2D and every layer of a Texture2DArray.
TEST_F(ObjectsTest, TextureUploadsKeepImageRows) {
  const int w = 5, h = 3;
  auto image = Image::create(w, h, PixelFormat::kRgb8);
  ASSERT_TRUE(image.ok());
  for (int y = 0; y < h; ++y) {
    for (int x = 0; x < w; ++x) {
      image->row(y)[3 * x + 0] = static_cast<std::uint8_t>(10 * x);
      image->row(y)[3 * x + 1] = static_cast<std::uint8_t>(100 + 10 * y);
      image->row(y)[3 * x + 2] = static_cast<std::uint8_t>(x * y);
    }
  }
  // A padded copy: stride 4 pixels wider than the image.
  Image padded = *image;
  padded.stride = 3 * (w + 4);
  padded.data.assign(static_cast<std::size_t>(padded.stride) * h, 0xee);
  for (int y = 0; y < h; ++y) std::copy_n(image->row(y), 3 * w, padded.row(y));

  const std::string fetch_2d = R"glsl(#version 450 core
layout(binding = 0) uniform sampler2D u_texture;
layout(location = 0) out vec4 colour;
void main() { colour = texelFetch(u_texture, ivec2(gl_FragCoord.xy), 0); }
)glsl";
  const std::string fetch_array = R"glsl(#version 450 core
layout(binding = 0) uniform sampler2DArray u_texture;
uniform int u_layer;
layout(location = 0) out vec4 colour;
void main() { colour = texelFetch(u_texture, ivec3(ivec2(gl_FragCoord.xy), u_layer), 0); }
)glsl";
  auto program_2d = Program::create("fetch2d", kFullScreenVertex, fetch_2d);
  ASSERT_TRUE(program_2d.ok()) << program_2d.error().message;
  auto program_array = Program::create("fetch_array", kFullScreenVertex, fetch_array);
  ASSERT_TRUE(program_array.ok()) << program_array.error().message;
  auto fb = Framebuffer::create({w, h, {ColorFormat::kRgba8}, DepthFormat::kNone});
  ASSERT_TRUE(fb.ok());
  auto vao = VertexArray::create();
  ASSERT_TRUE(vao.ok());
  fb->bind();
  vao->bind();
  glDisable(GL_DEPTH_TEST);
  glDisable(GL_CULL_FACE);

  auto expect_image = [&](const char* what) {
    auto back = fb->read_rgb8();
    ASSERT_TRUE(back.ok()) << back.error().message;
    EXPECT_EQ(back->data, image->data) << what;
  };
  for (const Image* source : {&*image, &padded}) {
    auto texture = Texture2D::from_image(*source);
    ASSERT_TRUE(texture.ok()) << texture.error().message;
    texture->bind(0);
    program_2d->use();
    glDrawArrays(GL_TRIANGLES, 0, 3);
    expect_image(source == &padded ? "Texture2D, padded stride" : "Texture2D");
  }
  auto array = Texture2DArray::create(w, h, 3, GL_RGBA8);
  ASSERT_TRUE(array.ok()) << array.error().message;
  ASSERT_TRUE(array->upload_layer(2, padded).ok());
  EXPECT_EQ(array->upload_layer(3, padded).error().code, ErrorCode::kOutOfRange);
  auto wrong_size = Image::create(w + 1, h, PixelFormat::kRgb8);
  EXPECT_EQ(array->upload_layer(0, *wrong_size).error().code, ErrorCode::kInvalidArgument);
  array->bind(0);
  program_array->set(*program_array->require_uniform("u_layer"), 2);
  program_array->use();
  glDrawArrays(GL_TRIANGLES, 0, 3);
  expect_image("Texture2DArray layer 2");
}

// Catches: query objects not counting (the occlusion query is one way to count XOR pixels).
TEST_F(ObjectsTest, SamplesPassedQueryCountsCoveredPixels) {
  auto fb = Framebuffer::create({16, 8, {ColorFormat::kR8}, DepthFormat::kNone});
  ASSERT_TRUE(fb.ok());
  const std::string fragment = R"glsl(#version 450 core
layout(location = 0) out float mask;
void main() { if (gl_FragCoord.x > 10.0) discard; mask = 1.0; }
)glsl";
  auto program = Program::create("half", kFullScreenVertex, fragment);
  ASSERT_TRUE(program.ok()) << program.error().message;
  auto query = Query::create(GL_SAMPLES_PASSED);
  ASSERT_TRUE(query.ok());
  auto timer = Query::create(GL_TIME_ELAPSED);
  ASSERT_TRUE(timer.ok());
  auto vao = VertexArray::create();
  fb->bind();
  vao->bind();
  program->use();
  glDisable(GL_DEPTH_TEST);
  timer->begin();
  query->begin();
  glDrawArrays(GL_TRIANGLES, 0, 3);
  query->end();
  timer->end();
  auto samples = query->result();
  ASSERT_TRUE(samples.ok()) << samples.error().message;
  EXPECT_EQ(*samples, 10u * 8u);  // pixel centres x + 0.5 <= 10: columns 0..9
  EXPECT_TRUE(timer->result().ok());
}

// Catches: a multisample framebuffer that is not multisampled (hard edges after the resolve),
// a resolve that shifts or flips the image, or a readback of the multisample buffer itself
// (undefined in GL) that is not refused. A half-plane x < 4.5 + 0.25 y is drawn: pixels fully
// inside read 255, fully outside 0, and the pixels the edge crosses a fraction in between.
TEST_F(ObjectsTest, MultisampleFramebufferResolvesToPartialCoverage) {
  FramebufferOptions o{16, 8, {ColorFormat::kR8}, DepthFormat::kDepth32f};
  o.samples = 4;
  auto msaa = Framebuffer::create(o);
  ASSERT_TRUE(msaa.ok()) << msaa.error().message;
  EXPECT_EQ(msaa->samples(), 4);
  auto single = Framebuffer::create({16, 8, {ColorFormat::kR8}, DepthFormat::kNone});
  ASSERT_TRUE(single.ok());
  const std::string vertex = R"glsl(#version 450 core
void main() {
  // Window x = 4.5 + 0.25 y on the right edge: a quad from x = -1 to that line.
  const vec2 p[4] = vec2[](vec2(0.0, 0.0), vec2(4.5, 0.0), vec2(0.0, 8.0), vec2(6.5, 8.0));
  vec2 w = p[gl_VertexID];
  gl_Position = vec4(w.x / 8.0 - 1.0, w.y / 4.0 - 1.0, 0.0, 1.0);
}
)glsl";
  const std::string fragment = R"glsl(#version 450 core
layout(location = 0) out float mask;
void main() { mask = 1.0; }
)glsl";
  auto program = Program::create("edge", vertex, fragment);
  ASSERT_TRUE(program.ok()) << program.error().message;
  auto vao = VertexArray::create();
  msaa->bind();
  msaa->clear_color(0, Eigen::Vector4f::Zero());
  vao->bind();
  program->use();
  glDisable(GL_DEPTH_TEST);
  glDrawArrays(GL_TRIANGLE_STRIP, 0, 4);
  auto refused = msaa->read_mono8(0);
  ASSERT_FALSE(refused.ok());
  EXPECT_NE(refused.error().message.find("resolve_to"), std::string::npos);
  ASSERT_TRUE(msaa->resolve_to(*single).ok());
  auto img = single->read_mono8(0);
  ASSERT_TRUE(img.ok()) << img.error().message;
  int partial = 0;
  for (int y = 0; y < 8; ++y) {
    const double edge = 4.5 + 0.25 * (y + 0.5);
    for (int x = 0; x < 16; ++x) {
      const uint8_t v = img->row(y)[x];
      if (x + 1 <= edge - 0.01) {
        EXPECT_EQ(v, 255) << x << "," << y;
      } else if (x >= edge + 0.01) {
        EXPECT_EQ(v, 0) << x << "," << y;
      } else if (v > 0 && v < 255) {
        ++partial;
      }
    }
  }
  EXPECT_GE(partial, 6);  // nearly every row's edge pixel is partly covered
  // A size or format mismatch is an error, not a silent partial copy.
  auto small = Framebuffer::create({8, 8, {ColorFormat::kR8}, DepthFormat::kNone});
  ASSERT_TRUE(small.ok());
  EXPECT_FALSE(msaa->resolve_to(*small).ok());
}

// Catches: framebuffer creation that accepts impossible sizes instead of reporting them.
TEST_F(ObjectsTest, FramebufferAndTextureSizesAreChecked) {
  auto zero = Framebuffer::create({0, 10});
  ASSERT_FALSE(zero.ok());
  EXPECT_EQ(zero.error().code, ErrorCode::kInvalidArgument);
  auto huge = Texture2D::create(1 << 20, 4, GL_RGBA8);
  ASSERT_FALSE(huge.ok());
  EXPECT_NE(huge.error().message.find("limit"), std::string::npos) << huge.error().message;
  auto nothing = Framebuffer::create({4, 4, {}, DepthFormat::kNone});
  EXPECT_FALSE(nothing.ok());
}

}  // namespace
}  // namespace fvv::gl
