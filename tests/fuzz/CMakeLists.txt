# Fuzz targets (docs/security.md "Fuzzing"). Each fuzz_<name>.cpp defines
# LLVMFuzzerTestOneInput over one parsing layer; corpus/<name>/ is its seed corpus,
# regressions/<name>/ the minimized inputs of every finding (each fixed in server/).
#
# Two builds use this file:
# * the normal (g++) test build: replay_<name> = the target + replay.cpp, a main that
#   feeds every corpus and regression file through it once (CTest fuzz_replay_<name>),
#   and fuzz_smoke, which builds the clang sub-build below in <build>/fuzz and fuzzes
#   every target for a few seconds (smoke.sh);
# * the clang sub-build (-DCAMBIUM_FUZZ=ON, top-level CMakeLists.txt): the libFuzzer
#   binaries fuzz_<name>, with ASan + UBSan.
set(CAMBIUM_FUZZ_TARGETS spec lsystem lsystem_expr skeleton)
set(_fuzz_libs_spec cambium_spec)
set(_fuzz_libs_lsystem cambium_lsystem)
set(_fuzz_libs_lsystem_expr cambium_lsystem)
set(_fuzz_libs_skeleton cambium_skeleton)

if(CAMBIUM_FUZZ)
  foreach(t ${CAMBIUM_FUZZ_TARGETS})
    add_executable(fuzz_${t} fuzz_${t}.cpp)
    target_include_directories(fuzz_${t} PRIVATE ${CMAKE_CURRENT_SOURCE_DIR})
    target_link_libraries(fuzz_${t} PRIVATE ${_fuzz_libs_${t}})
    target_link_options(fuzz_${t} PRIVATE ${CAMBIUM_FUZZ_LINK})
  endforeach()
  return()
endif()

foreach(t ${CAMBIUM_FUZZ_TARGETS})
  add_executable(replay_${t} fuzz_${t}.cpp replay.cpp)
  target_include_directories(replay_${t} PRIVATE ${CMAKE_CURRENT_SOURCE_DIR})
  target_link_libraries(replay_${t} PRIVATE ${_fuzz_libs_${t}})
  set(_dirs ${CMAKE_CURRENT_SOURCE_DIR}/corpus/${t})
  if(EXISTS ${CMAKE_CURRENT_SOURCE_DIR}/regressions/${t})
    list(APPEND _dirs ${CMAKE_CURRENT_SOURCE_DIR}/regressions/${t})
  endif()
  add_test(NAME fuzz_replay_${t} COMMAND replay_${t} ${_dirs})
endforeach()

# The clang sub-build + a short fuzzing run of every target; fails on any finding.
add_test(NAME fuzz_smoke
         COMMAND ${CMAKE_CURRENT_SOURCE_DIR}/smoke.sh ${PROJECT_SOURCE_DIR} ${PROJECT_BINARY_DIR}/fuzz)
set_tests_properties(fuzz_smoke PROPERTIES TIMEOUT 900)
