// Shader programs: compile and link GLSL 4.50 sources with errors a person can act on.
//
// A compile or link error (kInvalidArgument) carries the stage, the program's name, the
// driver's info log verbatim and, for every line number the log mentions, that line of the
// source, e.g.
//   program 'silhouette': fragment shader failed to compile:
//   0:7(3): error: `colour' undeclared
//   line 7: colour = vec4(1.0);
// Line numbers are those of the whole source string handed in (snippets included).
//
// Threads and lifetime: as every fvv::gl object (objects.h).
#pragma once

#include <Eigen/Core>
#include <span>
#include <string>
#include <string_view>
#include <vector>

#include "core/gl/objects.h"

namespace fvv::gl {

struct ShaderSource {
  GLenum stage = GL_VERTEX_SHADER;  // GL_VERTEX_SHADER, GL_FRAGMENT_SHADER, GL_GEOMETRY_SHADER,
                                    // GL_COMPUTE_SHADER, GL_TESS_*_SHADER
  std::string source;               // complete GLSL, starting with #version
};

// "vertex", "fragment", ... for a shader stage enum.
std::string_view stage_name(GLenum stage);

class Program {
 public:
  // Compiles every source and links them. `name` appears in error messages. When
  // `feedback_varyings` is not empty they are captured with transform feedback
  // (GL_INTERLEAVED_ATTRIBS), in that order. Errors: kInvalidArgument for an empty source
  // list, a compile or link failure (see above); kInternal for another GL error.
  static Result<Program> create(std::string_view name, std::span<const ShaderSource> sources,
                                std::span<const std::string> feedback_varyings = {});
  static Result<Program> create(std::string_view name, std::string_view vertex_source,
                                std::string_view fragment_source);
  static Result<Program> create_compute(std::string_view name, std::string_view compute_source);

  Program() = default;
  GLuint id() const { return handle_.get(); }
  const std::string& name() const { return name_; }
  void use() const { glUseProgram(handle_.get()); }

  // glGetUniformLocation: -1 when the program has no active uniform of that name (the driver
  // drops unused ones; setting -1 is a no-op in GL).
  GLint uniform_location(const char* name) const;
  // kNotFound naming the program and the uniform when it is not active.
  Result<GLint> require_uniform(const char* name) const;
  // Assigns the uniform block `block_name` to binding point `binding`. kNotFound when the
  // program has no such active block.
  Status bind_uniform_block(const char* block_name, GLuint binding) const;

  // glProgramUniform* (no use() needed). Eigen matrices are column-major like GLSL's.
  void set(GLint location, int value) const;
  void set(GLint location, float value) const;
  void set(GLint location, const Eigen::Vector2f& value) const;
  void set(GLint location, const Eigen::Vector3f& value) const;
  void set(GLint location, const Eigen::Vector4f& value) const;
  void set(GLint location, const Eigen::Matrix3f& value) const;
  void set(GLint location, const Eigen::Matrix4f& value) const;

 private:
  detail::Handle<detail::ProgramDeleter> handle_;
  std::string name_;
};

// The source lines an info log points at, one "line N: text" per line, for error messages.
// Understands Mesa's "0:N(C):", NVIDIA's "0(N) :" and the "ERROR: 0:N:" of others.
std::string quote_log_lines(std::string_view log, std::string_view source);

}  // namespace fvv::gl
