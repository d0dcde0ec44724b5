#include "core/gl/program.h"

#include <algorithm>
#include <regex>
#include <set>

#include "core/gl/context.h"

namespace fvv::gl {
namespace {

std::string shader_log(GLuint shader) {
  GLint length = 0;
  glGetShaderiv(shader, GL_INFO_LOG_LENGTH, &length);
  std::string log(static_cast<std::size_t>(std::max(length, 1)), '\0');
  GLsizei written = 0;
  glGetShaderInfoLog(shader, static_cast<GLsizei>(log.size()), &written, log.data());
  log.resize(static_cast<std::size_t>(std::max(written, 0)));
  return log;
}

std::string program_log(GLuint program) {
  GLint length = 0;
  glGetProgramiv(program, GL_INFO_LOG_LENGTH, &length);
  std::string log(static_cast<std::size_t>(std::max(length, 1)), '\0');
  GLsizei written = 0;
  glGetProgramInfoLog(program, static_cast<GLsizei>(log.size()), &written, log.data());
  log.resize(static_cast<std::size_t>(std::max(written, 0)));
  return log;
}

std::string trim_right(std::string s) {
  while (!s.empty() && (s.back() == '\n' || s.back() == ' ' || s.back() == '\0')) s.pop_back();
  return s;
}

}  // namespace

std::string_view stage_name(GLenum stage) {
  switch (stage) {
    case GL_VERTEX_SHADER:
      return "vertex";
    case GL_FRAGMENT_SHADER:
      return "fragment";
    case GL_GEOMETRY_SHADER:
      return "geometry";
    case GL_COMPUTE_SHADER:
      return "compute";
    case GL_TESS_CONTROL_SHADER:
      return "tessellation control";
    case GL_TESS_EVALUATION_SHADER:
      return "tessellation evaluation";
    default:
      return "unknown-stage";
  }
}

std::string quote_log_lines(std::string_view log, std::string_view source) {
  // Source lines, 1-based.
  std::vector<std::string_view> lines;
  for (std::size_t start = 0; start <= source.size();) {
    const std::size_t end = source.find('\n', start);
    lines.push_back(source.substr(start, end == std::string_view::npos ? end : end - start));
    if (end == std::string_view::npos) break;
    start = end + 1;
  }
  static const std::regex kPatterns[] = {
      std::regex(R"((\d+):(\d+)\((\d+)\))"),  // Mesa: 0:7(3):
      std::regex(R"((\d+)\((\d+)\) :)"),      // NVIDIA: 0(7) :
      std::regex(R"((\d+):(\d+):)"),          // others: ERROR: 0:7:
  };
  std::set<int> seen;
  std::string out;
  const std::string log_str(log);
  std::size_t start = 0;
  while (start < log_str.size()) {
    std::size_t end = log_str.find('\n', start);
    if (end == std::string::npos) end = log_str.size();
    const std::string log_line = log_str.substr(start, end - start);
    start = end + 1;
    for (const std::regex& pattern : kPatterns) {
      std::smatch m;
      if (!std::regex_search(log_line, m, pattern)) continue;
      const int line = std::stoi(m[2].str());
      if (line >= 1 && line <= static_cast<int>(lines.size()) && seen.insert(line).second) {
        out += fmt::format("line {}: {}\n", line, lines[static_cast<std::size_t>(line - 1)]);
      }
      break;
    }
  }
  return trim_right(out);
}

Result<Program> Program::create(std::string_view name, std::span<const ShaderSource> sources,
                                std::span<const std::string> feedback_varyings) {
  if (sources.empty()) {
    return make_error(ErrorCode::kInvalidArgument, "program '{}': no shader sources", name);
  }
  FVV_TRY(check_gl_error(
      fmt::format("an earlier GL call left an error (found before program '{}')", name)));
  Program program;
  program.name_ = std::string(name);
  program.handle_ = detail::Handle<detail::ProgramDeleter>(glCreateProgram());
  if (program.id() == 0) {
    return make_error(ErrorCode::kInternal, "program '{}': glCreateProgram failed ({})", name,
                      gl_error_name(glGetError()));
  }
  std::vector<detail::Handle<detail::ShaderDeleter>> shaders;
  for (const ShaderSource& s : sources) {
    detail::Handle<detail::ShaderDeleter> shader(glCreateShader(s.stage));
    if (shader.get() == 0) {
      return make_error(ErrorCode::kInvalidArgument,
                        "program '{}': cannot create a {} shader (stage {:#x}): {}", name,
                        stage_name(s.stage), s.stage, gl_error_name(glGetError()));
    }
    const GLchar* text = s.source.c_str();
    const GLint length = static_cast<GLint>(s.source.size());
    glShaderSource(shader.get(), 1, &text, &length);
    glCompileShader(shader.get());
    GLint ok = GL_FALSE;
    glGetShaderiv(shader.get(), GL_COMPILE_STATUS, &ok);
    if (ok != GL_TRUE) {
      const std::string log = trim_right(shader_log(shader.get()));
      const std::string quoted = quote_log_lines(log, s.source);
      return make_error(ErrorCode::kInvalidArgument,
                        "program '{}': {} shader failed to compile:\n{}{}{}", name,
                        stage_name(s.stage), log, quoted.empty() ? "" : "\n", quoted);
    }
    glAttachShader(program.id(), shader.get());
    shaders.push_back(std::move(shader));
  }
  if (!feedback_varyings.empty()) {
    std::vector<const GLchar*> names;
    for (const std::string& v : feedback_varyings) names.push_back(v.c_str());
    glTransformFeedbackVaryings(program.id(), static_cast<GLsizei>(names.size()), names.data(),
                                GL_INTERLEAVED_ATTRIBS);
  }
  glLinkProgram(program.id());
  // The shaders are flagged for deletion when their handles die; detach so that they go now.
  for (const auto& shader : shaders) glDetachShader(program.id(), shader.get());
  GLint linked = GL_FALSE;
  glGetProgramiv(program.id(), GL_LINK_STATUS, &linked);
  if (linked != GL_TRUE) {
    return make_error(ErrorCode::kInvalidArgument, "program '{}': link failed:\n{}", name,
                      trim_right(program_log(program.id())));
  }
  FVV_TRY(check_gl_error(fmt::format("program '{}'", name)));
  return program;
}

Result<Program> Program::create(std::string_view name, std::string_view vertex_source,
                                std::string_view fragment_source) {
  const ShaderSource sources[] = {{GL_VERTEX_SHADER, std::string(vertex_source)},
                                  {GL_FRAGMENT_SHADER, std::string(fragment_source)}};
  return create(name, sources);
}

Result<Program> Program::create_compute(std::string_view name, std::string_view compute_source) {
  const ShaderSource sources[] = {{GL_COMPUTE_SHADER, std::string(compute_source)}};
  return create(name, sources);
}

GLint Program::uniform_location(const char* uniform) const {
  return glGetUniformLocation(handle_.get(), uniform);
}

Result<GLint> Program::require_uniform(const char* uniform) const {
  const GLint location = uniform_location(uniform);
  if (location < 0) {
    return make_error(ErrorCode::kNotFound, "program '{}' has no active uniform '{}'", name_,
                      uniform);
  }
  return location;
}

Status Program::bind_uniform_block(const char* block_name, GLuint binding) const {
  const GLuint index = glGetUniformBlockIndex(handle_.get(), block_name);
  if (index == GL_INVALID_INDEX) {
    return make_error(ErrorCode::kNotFound, "program '{}' has no active uniform block '{}'", name_,
                      block_name);
  }
  glUniformBlockBinding(handle_.get(), index, binding);
  return {};
}

void Program::set(GLint location, int value) const {
  glProgramUniform1i(handle_.get(), location, value);
}
void Program::set(GLint location, float value) const {
  glProgramUniform1f(handle_.get(), location, value);
}
void Program::set(GLint location, const Eigen::Vector2f& value) const {
  glProgramUniform2fv(handle_.get(), location, 1, value.data());
}
void Program::set(GLint location, const Eigen::Vector3f& value) const {
  glProgramUniform3fv(handle_.get(), location, 1, value.data());
}
void Program::set(GLint location, const Eigen::Vector4f& value) const {
  glProgramUniform4fv(handle_.get(), location, 1, value.data());
}
void Program::set(GLint location, const Eigen::Matrix3f& value) const {
  glProgramUniformMatrix3fv(handle_.get(), location, 1, GL_FALSE, value.data());
}
void Program::set(GLint location, const Eigen::Matrix4f& value) const {
  glProgramUniformMatrix4fv(handle_.get(), location, 1, GL_FALSE, value.data());
}

}  // namespace fvv::gl
