// The one place that includes the EGL and OpenGL headers for fvv::gl.
//
// GL flavour: desktop OpenGL 4.5 core profile (docs/gl.md says why). Entry points are not loaded
// at run time: we link libOpenGL.so.0 (GLVND), which exports every GL function of gl.xml and
// dispatches each call to the vendor library (Mesa, NVIDIA) of the context current on the calling
// thread. That is why GL_GLEXT_PROTOTYPES is defined before glcorearb.h: it declares the 4.5
// functions as ordinary externs. A call with no current context goes to a no-op stub (no crash).
// Context::create() checks that the context is really 4.5 core before anything is drawn.
#pragma once

#include <EGL/egl.h>
#include <EGL/eglext.h>

#ifndef GL_GLEXT_PROTOTYPES
#define GL_GLEXT_PROTOTYPES 1
#endif
#include <GL/glcorearb.h>
