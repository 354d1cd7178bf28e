#define GL_GLEXT_PROTOTYPES 1
#include "data/render/renderer.h"

#include <GL/gl.h>
#include <GL/glext.h>
#include <GL/osmesa.h>

#include <Eigen/Dense>
#include <cmath>
#include <cstring>

#include "pipeline/check.h"

namespace zsnav::data {

using pipeline::Status;

namespace {

const char* kVertexShader = R"(#version 330 core
layout(location = 0) in vec3 a_pos;
layout(location = 1) in vec3 a_normal;
layout(location = 2) in vec3 a_local;
layout(location = 3) in vec3 a_col_a;
layout(location = 4) in vec3 a_col_b;
layout(location = 5) in vec4 a_params;
layout(location = 6) in float a_id;
uniform mat4 u_view;
uniform mat4 u_proj;
out vec3 v_pos; out vec3 v_normal; out vec3 v_local; out vec3 v_col_a; out vec3 v_col_b;
out vec4 v_params; flat out uint v_id; out float v_depth;
void main() {
  vec4 eye = u_view * vec4(a_pos, 1.0);
  v_pos = a_pos; v_normal = a_normal; v_local = a_local; v_col_a = a_col_a; v_col_b = a_col_b;
  v_params = a_params; v_id = uint(a_id + 0.5); v_depth = -eye.z;
  gl_Position = u_proj * eye;
}
)";

// Procedural textures (per material pattern) and Blinn-Phong lighting: a
// ceiling key light, a soft fill from the camera, ambient, emission.
const char* kFragmentShader = R"(#version 330 core
in vec3 v_pos; in vec3 v_normal; in vec3 v_local; in vec3 v_col_a; in vec3 v_col_b;
in vec4 v_params; flat in uint v_id; in float v_depth;
uniform vec3 u_eye;
uniform vec3 u_light;
layout(location = 0) out vec4 o_color;
layout(location = 1) out uint o_id;
layout(location = 2) out float o_depth;
float hash(vec3 p) { return fract(sin(dot(p, vec3(12.9898, 78.233, 37.719))) * 43758.5453); }
void main() {
  vec3 n = normalize(v_normal);
  if (!gl_FrontFacing) n = -n;
  vec3 view = normalize(u_eye - v_pos);
  if (dot(n, view) < 0.0) n = -n;
  int pattern = int(v_params.x + 0.5);
  float s = v_params.y;
  vec2 uv = abs(n.y) > 0.5 ? v_local.xz : vec2(v_local.x + v_local.z, v_local.y);
  float t = 0.0;
  if (pattern == 1) t = 0.25 * step(0.5, fract(uv.y * s * 4.0));
  else if (pattern == 2) t = 0.3 + 0.3 * sin((uv.x + 0.15 * sin(uv.y * 7.0)) * s * 2.0);
  else if (pattern == 3) t = 0.6 * mod(floor(uv.x * s) + floor(uv.y * s), 2.0);
  else if (pattern == 4) t = 0.5 * step(0.7, fract(uv.y * s * 3.0));
  else if (pattern == 5) t = hash(floor(vec3(uv * s * 3.0, float(v_id))));
  vec3 albedo = mix(v_col_a, v_col_b, t);
  vec3 l = normalize(u_light - v_pos);
  float dist = length(u_light - v_pos);
  float key = max(dot(n, l), 0.0) * 0.75 / (1.0 + 0.08 * dist * dist);
  float fill = 0.25 * max(dot(n, view), 0.0);
  vec3 h = normalize(l + view);
  float shin = v_params.z;
  float spec = shin * 0.35 * pow(max(dot(n, h), 0.0), mix(4.0, 64.0, shin));
  vec3 c = albedo * (0.32 + key + fill) + vec3(spec) + albedo * v_params.w;
  o_color = vec4(clamp(c, 0.0, 1.0), 1.0);
  o_id = v_id;
  o_depth = v_depth;
}
)";

Status CompileShader(GLuint sh, const char* src, const char* what) {
  glShaderSource(sh, 1, &src, nullptr);
  glCompileShader(sh);
  GLint ok = 0;
  glGetShaderiv(sh, GL_COMPILE_STATUS, &ok);
  if (!ok) {
    char log[2048];
    glGetShaderInfoLog(sh, sizeof(log), nullptr, log);
    return Status::Environment(std::string("Renderer::Create(): ") + what + " shader failed to compile: " + log);
  }
  return Status::Ok();
}

}  // namespace

struct Renderer::Impl {
  OSMesaContext ctx = nullptr;
  std::vector<uint8_t> dummy;  // the context's default buffer (unused: we draw to the FBO)
  GLuint program = 0, vao = 0, vbo = 0, fbo = 0, rb[4] = {0, 0, 0, 0};
  GLint u_view = -1, u_proj = -1, u_eye = -1, u_light = -1;
  GLsizei vertex_count = 0;
  int cols = 1, rows = 1;  // atlas of tiles
  std::vector<uint8_t> rgb;
  std::vector<uint16_t> ids;
  std::vector<float> depth;
  std::vector<Box2> room_rects;
  ~Impl() {
    if (ctx) {
      if (vbo) glDeleteBuffers(1, &vbo);
      if (vao) glDeleteVertexArrays(1, &vao);
      if (fbo) glDeleteFramebuffers(1, &fbo);
      glDeleteRenderbuffers(4, rb);
      if (program) glDeleteProgram(program);
      OSMesaDestroyContext(ctx);
    }
  }
};

Renderer::~Renderer() = default;

pipeline::StatusOr<std::unique_ptr<Renderer>> Renderer::Create(const RenderOptions& opt) {
  std::unique_ptr<Renderer> r(new Renderer());
  r->opt_ = opt;
  r->impl_ = std::make_unique<Impl>();
  Impl& m = *r->impl_;
  const int attribs[] = {OSMESA_FORMAT,
                         OSMESA_RGBA,
                         OSMESA_DEPTH_BITS,
                         0,
                         OSMESA_PROFILE,
                         OSMESA_CORE_PROFILE,
                         OSMESA_CONTEXT_MAJOR_VERSION,
                         3,
                         OSMESA_CONTEXT_MINOR_VERSION,
                         3,
                         0};
  m.ctx = OSMesaCreateContextAttribs(attribs, nullptr);
  if (!m.ctx)
    return Status::Environment(
        "Renderer::Create(): OSMesaCreateContextAttribs failed for an OpenGL 3.3 core context. Hint: install "
        "libosmesa6 (Mesa's llvmpipe); check MESA_* / LP_* environment variables.");
  m.dummy.resize(4 * 16 * 16);
  if (!OSMesaMakeCurrent(m.ctx, m.dummy.data(), GL_UNSIGNED_BYTE, 16, 16))
    return Status::Environment("Renderer::Create(): OSMesaMakeCurrent failed");
  GLuint vs = glCreateShader(GL_VERTEX_SHADER), fs = glCreateShader(GL_FRAGMENT_SHADER);
  ZSNAV_RETURN_IF_ERROR(CompileShader(vs, kVertexShader, "vertex"));
  ZSNAV_RETURN_IF_ERROR(CompileShader(fs, kFragmentShader, "fragment"));
  m.program = glCreateProgram();
  glAttachShader(m.program, vs);
  glAttachShader(m.program, fs);
  glLinkProgram(m.program);
  glDeleteShader(vs);
  glDeleteShader(fs);
  GLint ok = 0;
  glGetProgramiv(m.program, GL_LINK_STATUS, &ok);
  if (!ok) return Status::Environment("Renderer::Create(): shader program failed to link");
  m.u_view = glGetUniformLocation(m.program, "u_view");
  m.u_proj = glGetUniformLocation(m.program, "u_proj");
  m.u_eye = glGetUniformLocation(m.program, "u_eye");
  m.u_light = glGetUniformLocation(m.program, "u_light");
  if (opt.max_batch < 1 || opt.max_batch > 64)
    return Status::InvalidArgument("Renderer::Create(): max_batch: expected 1..64, got " +
                                   std::to_string(opt.max_batch));
  m.cols = 1;
  while (m.cols * m.cols < opt.max_batch) ++m.cols;
  m.rows = (opt.max_batch + m.cols - 1) / m.cols;
  const int AW = m.cols * opt.width, AH = m.rows * opt.height;
  // Render targets: colour RGBA8, instance R16UI, depth R32F, z-buffer.
  glGenFramebuffers(1, &m.fbo);
  glBindFramebuffer(GL_FRAMEBUFFER, m.fbo);
  glGenRenderbuffers(4, m.rb);
  const GLenum formats[4] = {GL_RGBA8, GL_R16UI, GL_R32F, GL_DEPTH_COMPONENT24};
  const GLenum points[4] = {GL_COLOR_ATTACHMENT0, GL_COLOR_ATTACHMENT1, GL_COLOR_ATTACHMENT2, GL_DEPTH_ATTACHMENT};
  for (int i = 0; i < 4; ++i) {
    glBindRenderbuffer(GL_RENDERBUFFER, m.rb[i]);
    glRenderbufferStorage(GL_RENDERBUFFER, formats[i], AW, AH);
    glFramebufferRenderbuffer(GL_FRAMEBUFFER, points[i], GL_RENDERBUFFER, m.rb[i]);
  }
  if (glCheckFramebufferStatus(GL_FRAMEBUFFER) != GL_FRAMEBUFFER_COMPLETE)
    return Status::Environment("Renderer::Create(): framebuffer with RGBA8 + R16UI + R32F targets is incomplete");
  const GLenum bufs[3] = {GL_COLOR_ATTACHMENT0, GL_COLOR_ATTACHMENT1, GL_COLOR_ATTACHMENT2};
  glDrawBuffers(3, bufs);
  glEnable(GL_DEPTH_TEST);
  glEnable(GL_SCISSOR_TEST);
  glDisable(GL_CULL_FACE);
  glGenVertexArrays(1, &m.vao);
  glGenBuffers(1, &m.vbo);
  return r;
}

std::string Renderer::gl_renderer() const {
  const GLubyte* s = glGetString(GL_RENDERER);
  return s ? reinterpret_cast<const char*>(s) : "unknown";
}

Status Renderer::LoadScene(const Scene& scene, const Catalog& catalog) {
  std::vector<float> v = BuildSceneMesh(scene, catalog);
  Impl& m = *impl_;
  glBindVertexArray(m.vao);
  glBindBuffer(GL_ARRAY_BUFFER, m.vbo);
  glBufferData(GL_ARRAY_BUFFER, static_cast<GLsizeiptr>(v.size() * sizeof(float)), v.data(), GL_STATIC_DRAW);
  const int sizes[7] = {3, 3, 3, 3, 3, 4, 1};
  int offset = 0;
  for (int i = 0; i < 7; ++i) {
    glEnableVertexAttribArray(static_cast<GLuint>(i));
    glVertexAttribPointer(static_cast<GLuint>(i), sizes[i], GL_FLOAT, GL_FALSE, kVertexFloats * sizeof(float),
                          reinterpret_cast<void*>(static_cast<uintptr_t>(offset * sizeof(float))));
    offset += sizes[i];
  }
  m.vertex_count = static_cast<GLsizei>(v.size() / kVertexFloats);
  triangles_ = m.vertex_count / 3;
  m.room_rects.clear();
  for (const auto& r : scene.rooms) m.room_rects.push_back(r.rect);
  if (glGetError() != GL_NO_ERROR) return Status::Environment("Renderer::LoadScene(): GL error while uploading");
  return Status::Ok();
}

CameraAxes AxesOf(const CameraPose& pose) {
  const float yaw = static_cast<float>(pose.rotation) * 3.14159265f / 180.f;
  const float pitch = static_cast<float>(pose.horizon) * 3.14159265f / 180.f;
  CameraAxes a;
  a.f = Eigen::Vector3f(std::sin(yaw) * std::cos(pitch), -std::sin(pitch), std::cos(yaw) * std::cos(pitch));
  a.s = a.f.cross(Eigen::Vector3f(0, 1, 0)).normalized();
  a.u = a.s.cross(a.f);
  return a;
}

Eigen::Vector3f BackProject(const RenderOptions& o, const CameraPose& pose, double cx, double cy, double depth) {
  const double t = std::tan(o.fov_deg * M_PI / 360.0), aspect = double(o.width) / o.height;
  const float xc = float((2 * cx - 1) * t * aspect * depth), yc = float((1 - 2 * cy) * t * depth);
  const CameraAxes a = AxesOf(pose);
  const Eigen::Vector3f eye(pose.x, float(o.camera_height), pose.z);
  return eye + a.s * xc + a.u * yc + a.f * float(depth);
}

void Renderer::Render(const CameraPose& pose, Frame* out) { RenderBatch(&pose, 1, out); }

void Renderer::RenderBatch(const CameraPose* poses, int n, Frame* out) {
  Impl& m = *impl_;
  ZSNAV_CHECK(n >= 1 && n <= opt_.max_batch) << "Renderer::RenderBatch(): n";
  const int W = opt_.width, H = opt_.height;
  const float near = 0.05f, far = 30.f, t = std::tan(static_cast<float>(opt_.fov_deg) * 3.14159265f / 360.f);
  const float aspect = static_cast<float>(W) / static_cast<float>(H);
  Eigen::Matrix4f proj = Eigen::Matrix4f::Zero();
  proj(0, 0) = 1.f / (aspect * t);
  proj(1, 1) = -1.f / t;  // flipped: row 0 of the read-back is the top row
  proj(2, 2) = -(far + near) / (far - near);
  proj(2, 3) = -2.f * far * near / (far - near);
  proj(3, 2) = -1.f;
  glUseProgram(m.program);
  glUniformMatrix4fv(m.u_proj, 1, GL_FALSE, proj.data());
  glBindFramebuffer(GL_FRAMEBUFFER, m.fbo);
  glBindVertexArray(m.vao);
  const int used_rows = (n + m.cols - 1) / m.cols, used_cols = n < m.cols ? n : m.cols;
  const int AW = used_cols * W, AH = used_rows * H;
  glScissor(0, 0, AW, AH);
  const float black[4] = {0, 0, 0, 1}, zero[4] = {0, 0, 0, 0};
  const GLuint zero_id[4] = {0, 0, 0, 0};
  glClearBufferfv(GL_COLOR, 0, black);
  glClearBufferuiv(GL_COLOR, 1, zero_id);
  glClearBufferfv(GL_COLOR, 2, zero);
  glClear(GL_DEPTH_BUFFER_BIT);
  for (int k = 0; k < n; ++k) {
    const CameraPose& pose = poses[k];
    Eigen::Vector3f eye(pose.x, static_cast<float>(opt_.camera_height), pose.z);
    const CameraAxes ax = AxesOf(pose);
    const Eigen::Vector3f &s = ax.s, &u = ax.u, &f = ax.f;
    Eigen::Matrix4f view = Eigen::Matrix4f::Identity();
    view.block<1, 3>(0, 0) = s.transpose();
    view.block<1, 3>(1, 0) = u.transpose();
    view.block<1, 3>(2, 0) = -f.transpose();
    view(0, 3) = -s.dot(eye), view(1, 3) = -u.dot(eye), view(2, 3) = f.dot(eye);
    // The key light hangs from the ceiling of the room the camera is in.
    Eigen::Vector3f light(pose.x, 2.4f, pose.z);
    for (const auto& r : m.room_rects)
      if (r.Contains(pose.x, pose.z)) light = {0.5f * (r.x0 + r.x1), 2.4f, 0.5f * (r.z0 + r.z1)};
    // Tile k: column k % cols, row k / cols from the top of the read-back.
    const int tx = (k % m.cols) * W, ty = (k / m.cols) * H;
    glViewport(tx, ty, W, H);
    glScissor(tx, ty, W, H);
    glUniformMatrix4fv(m.u_view, 1, GL_FALSE, view.data());
    glUniform3fv(m.u_eye, 1, eye.data());
    glUniform3fv(m.u_light, 1, light.data());
    glDrawArrays(GL_TRIANGLES, 0, m.vertex_count);
  }
  m.rgb.resize(size_t(AW) * AH * 4);
  m.ids.resize(size_t(AW) * AH);
  m.depth.resize(size_t(AW) * AH);
  glPixelStorei(GL_PACK_ALIGNMENT, 1);
  glReadBuffer(GL_COLOR_ATTACHMENT0);
  glReadPixels(0, 0, AW, AH, GL_RGBA, GL_UNSIGNED_BYTE, m.rgb.data());  // RGBA: the buffer's own layout (fast path)
  glReadBuffer(GL_COLOR_ATTACHMENT1);
  glReadPixels(0, 0, AW, AH, GL_RED_INTEGER, GL_UNSIGNED_SHORT, m.ids.data());
  glReadBuffer(GL_COLOR_ATTACHMENT2);
  glReadPixels(0, 0, AW, AH, GL_RED, GL_FLOAT, m.depth.data());
  // With the flipped projection, a tile's image row y sits at atlas row
  // ty + y counted from the bottom of the framebuffer = row ty + y of the
  // read-back: tiles are contiguous row blocks.
  for (int k = 0; k < n; ++k) {
    Frame& fr = out[k];
    fr.width = W, fr.height = H;
    fr.rgb.resize(size_t(W) * H * 3);
    fr.instance.resize(size_t(W) * H);
    fr.depth.resize(size_t(W) * H);
    const int tx = (k % m.cols) * W, ty = (k / m.cols) * H;
    for (int y = 0; y < H; ++y) {
      const size_t src = size_t(ty + y) * AW + tx, dst = size_t(y) * W;
      const uint8_t* in = &m.rgb[src * 4];
      uint8_t* o = &fr.rgb[dst * 3];
      for (int x = 0; x < W; ++x) o[3 * x] = in[4 * x], o[3 * x + 1] = in[4 * x + 1], o[3 * x + 2] = in[4 * x + 2];
      std::memcpy(&fr.instance[dst], &m.ids[src], size_t(W) * sizeof(uint16_t));
      std::memcpy(&fr.depth[dst], &m.depth[src], size_t(W) * sizeof(float));
    }
  }
}

}  // namespace zsnav::data
