# Kernels are real .cl/.h files. They are flattened and embedded into the binary with a
# SHA-256 of their text (part of every cache key); server/compute checks that the
# embedded program builds on the default OpenCL device as a build step.
file(GLOB CAMBIUM_KERNEL_DEPS CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/*.h
     ${CMAKE_CURRENT_SOURCE_DIR}/*.inc ${CMAKE_CURRENT_SOURCE_DIR}/*.cl)
set(_embedded ${CMAKE_CURRENT_BINARY_DIR}/eval_cl.cpp)
add_custom_command(
  OUTPUT ${_embedded}
  COMMAND Python3::Interpreter ${PROJECT_SOURCE_DIR}/cmake/embed_kernel.py
          ${CMAKE_CURRENT_SOURCE_DIR}/eval.cl ${_embedded} eval
  DEPENDS ${CAMBIUM_KERNEL_DEPS} ${PROJECT_SOURCE_DIR}/cmake/embed_kernel.py
  COMMENT "Embedding OpenCL kernels")
# The particle-flow kernels (flow.cl, issue 7) are a second embedded program.
set(_embedded_flow ${CMAKE_CURRENT_BINARY_DIR}/flow_cl.cpp)
add_custom_command(
  OUTPUT ${_embedded_flow}
  COMMAND Python3::Interpreter ${PROJECT_SOURCE_DIR}/cmake/embed_kernel.py
          ${CMAKE_CURRENT_SOURCE_DIR}/flow.cl ${_embedded_flow} flow
  DEPENDS ${CAMBIUM_KERNEL_DEPS} ${PROJECT_SOURCE_DIR}/cmake/embed_kernel.py
  COMMENT "Embedding OpenCL flow kernels")
# The preview ray-marcher (render.cl, issue 9) is a third embedded program; its symbols
# are declared where they are used (server/compute/runtime.cpp).
set(_embedded_render ${CMAKE_CURRENT_BINARY_DIR}/render_cl.cpp)
add_custom_command(
  OUTPUT ${_embedded_render}
  COMMAND Python3::Interpreter ${PROJECT_SOURCE_DIR}/cmake/embed_kernel.py
          ${CMAKE_CURRENT_SOURCE_DIR}/render.cl ${_embedded_render} render
  DEPENDS ${CAMBIUM_KERNEL_DEPS} ${PROJECT_SOURCE_DIR}/cmake/embed_kernel.py
  COMMENT "Embedding OpenCL render kernels")
add_library(cambium_kernels STATIC ${_embedded} ${_embedded_flow} ${_embedded_render} kernels.hpp)
# Host code includes the math headers as "kernels/field_host.h".
target_include_directories(cambium_kernels PUBLIC ${PROJECT_SOURCE_DIR})
