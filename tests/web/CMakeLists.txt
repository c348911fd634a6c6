# The web viewer in a real browser (playwright-core driving Debian's chromium headless):
# only where the viewer is built into cambiumd (node and npm at build time).
if(CAMBIUM_WEB_UI_BUILT)
  add_test(NAME web_viewer
           COMMAND ${CAMBIUM_NODE} ${CMAKE_CURRENT_SOURCE_DIR}/web_viewer.cjs ${PROJECT_BINARY_DIR})
  # deploy/test.sh installs tests/e2e/package.json (playwright-core) in build/e2e-tools.
  set_tests_properties(web_viewer PROPERTIES
    ENVIRONMENT "POCL_CACHE_DIR=${PROJECT_BINARY_DIR}/pocl-cache;NODE_PATH=${PROJECT_BINARY_DIR}/e2e-tools/node_modules"
    TIMEOUT 600 PROCESSORS 2)
  # The viewer with "material": {"type": "bark"} (its own chromium and cambiumd, ~80 s).
  add_test(NAME web_material
           COMMAND ${CAMBIUM_NODE} ${CMAKE_CURRENT_SOURCE_DIR}/web_material.cjs ${PROJECT_BINARY_DIR})
  set_tests_properties(web_material PROPERTIES
    ENVIRONMENT "POCL_CACHE_DIR=${PROJECT_BINARY_DIR}/pocl-cache;NODE_PATH=${PROJECT_BINARY_DIR}/e2e-tools/node_modules"
    TIMEOUT 400 PROCESSORS 2)
  # The octahedral impostor material beside the mesh (issue 26 part 2; its own chromium and cambiumd).
  add_test(NAME web_impostor
           COMMAND ${CAMBIUM_NODE} ${CMAKE_CURRENT_SOURCE_DIR}/web_impostor.cjs ${PROJECT_BINARY_DIR})
  set_tests_properties(web_impostor PROPERTIES
    ENVIRONMENT "POCL_CACHE_DIR=${PROJECT_BINARY_DIR}/pocl-cache;NODE_PATH=${PROJECT_BINARY_DIR}/e2e-tools/node_modules"
    TIMEOUT 400 PROCESSORS 2)
  # The forest view (?operation=ID) and the batch's 3D Tiles tileset in 3d-tiles-renderer
  # (issue 26 parts 3, 4; its own chromium, cambiumd and batch, ~60 s).
  add_test(NAME web_forest
           COMMAND ${CAMBIUM_NODE} ${CMAKE_CURRENT_SOURCE_DIR}/web_forest.cjs ${PROJECT_BINARY_DIR})
  set_tests_properties(web_forest PROPERTIES
    ENVIRONMENT "POCL_CACHE_DIR=${PROJECT_BINARY_DIR}/pocl-cache;NODE_PATH=${PROJECT_BINARY_DIR}/e2e-tools/node_modules"
    TIMEOUT 600 PROCESSORS 2)
endif()

# How the page finds the text a problem's JSON pointer names (node's test runner; no build).
if(CAMBIUM_NODE)
  add_test(NAME web_pointer COMMAND ${CAMBIUM_NODE} --test ${CMAKE_CURRENT_SOURCE_DIR}/pointer_test.mjs)
endif()
