# HTTP layer: cambiumd's REST API over cpp-httplib (the only code that includes httplib.h).
# proto/openapi.json is embedded at build time (and must parse as JSON to build), served
# at GET /openapi.json.
cambium_embed_json(_openapi_cpp ${PROJECT_SOURCE_DIR}/proto/openapi.json cambium::http::embedded openapi)

# The spec schema it references is served beside it (GET /spec-v1.schema.json).
cambium_embed_json(_schema_cpp ${PROJECT_SOURCE_DIR}/proto/spec-v1.schema.json cambium::http::embedded spec_schema)

add_library(cambium_http STATIC
  service.cpp state.cpp compute_gate.cpp body.cpp cors.cpp respond.cpp
  assets.cpp operations.cpp queries.cpp status.cpp
  routes.cpp negotiate.cpp guard.cpp options.cpp metrics.cpp worker_pool.cpp json_body.cpp watchdog.cpp
  ${_openapi_cpp} ${_schema_cpp})
target_link_libraries(cambium_http
  PUBLIC cambium_engine cambium_cache cambium_asset cambium_batch Threads::Threads
  PRIVATE PkgConfig::HTTPLIB)

# The web viewer (client/web, served at /): `npm ci` into the build tree (pinned by
# client/web/package-lock.json), esbuild bundles three.js and the page, and
# cmake/embed_web.py embeds the files. Without npm (or with -DCAMBIUM_WEB_UI=OFF) the
# server still builds and / answers a problem saying the viewer was not built.
option(CAMBIUM_WEB_UI "Build the web viewer into cambiumd (needs node and npm)" ON)
find_program(CAMBIUM_NPM npm)
find_program(CAMBIUM_NODE node)
set(_web_src_dir ${PROJECT_SOURCE_DIR}/client/web)
set(_web_dir ${PROJECT_BINARY_DIR}/web-ui)
set(_web_cpp ${CMAKE_CURRENT_BINARY_DIR}/web_ui_files.cpp)
# Rewritten (and so newer) only when the choice changes: either command below reruns then.
set(_web_mode ${CMAKE_CURRENT_BINARY_DIR}/web_ui_mode.txt)
if(CAMBIUM_WEB_UI AND CAMBIUM_NPM AND CAMBIUM_NODE)
  file(CONFIGURE OUTPUT ${_web_mode} CONTENT "built")
  set(CAMBIUM_WEB_UI_BUILT ON CACHE INTERNAL "the web viewer is embedded in cambiumd")
  set(_web_stamp ${_web_dir}/node_modules/.cambium-npm-ci)
  add_custom_command(
    OUTPUT ${_web_stamp}
    COMMAND ${CMAKE_COMMAND} -E make_directory ${_web_dir}
    COMMAND ${CMAKE_COMMAND} -E copy ${_web_src_dir}/package.json ${_web_src_dir}/package-lock.json ${_web_dir}/
    COMMAND ${CAMBIUM_NPM} ci --no-audit --no-fund --loglevel=error --prefix ${_web_dir}
    COMMAND ${CMAKE_COMMAND} -E touch ${_web_stamp}
    DEPENDS ${_web_src_dir}/package.json ${_web_src_dir}/package-lock.json
    COMMENT "npm ci for the web viewer (client/web)"
    VERBATIM)
  file(GLOB _web_sources CONFIGURE_DEPENDS ${_web_src_dir}/src/*)
  add_custom_command(
    OUTPUT ${_web_cpp}
    COMMAND ${CAMBIUM_NODE} ${_web_src_dir}/build.mjs ${_web_dir}/dist --node-modules ${_web_dir}/node_modules
    COMMAND Python3::Interpreter ${PROJECT_SOURCE_DIR}/cmake/embed_web.py ${_web_dir}/dist ${_web_cpp}
    DEPENDS ${_web_stamp} ${_web_sources} ${_web_src_dir}/build.mjs ${PROJECT_SOURCE_DIR}/cmake/embed_web.py
            ${_web_mode}
    COMMENT "Bundling and embedding the web viewer (esbuild)"
    VERBATIM)
else()
  set(CAMBIUM_WEB_UI_BUILT OFF CACHE INTERNAL "the web viewer is embedded in cambiumd")
  if(NOT CAMBIUM_WEB_UI)
    set(_why "it was turned off with -DCAMBIUM_WEB_UI=OFF; configure with -DCAMBIUM_WEB_UI=ON and rebuild")
  else()
    set(_why "node and npm were not found at build time; install them with deploy/install-deps.sh and rebuild")
  endif()
  message(STATUS "Web viewer not built: ${_why}")
  file(CONFIGURE OUTPUT ${_web_mode} CONTENT "not built: ${_why}")
  add_custom_command(
    OUTPUT ${_web_cpp}
    COMMAND Python3::Interpreter ${PROJECT_SOURCE_DIR}/cmake/embed_web.py --none "${_why}" ${_web_cpp}
    DEPENDS ${PROJECT_SOURCE_DIR}/cmake/embed_web.py ${_web_mode}
    COMMENT "Web viewer not built: ${_why}"
    VERBATIM)
endif()
target_sources(cambium_http PRIVATE web_ui.cpp ${_web_cpp})
