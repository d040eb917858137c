# Benchmarks (built when SURFSTREAM_BUILD_BENCH=ON; needs OpenVDB — see bench/README.md).
# openvdb_peer.cpp is the only translation unit that includes OpenVDB headers.
add_executable(openvdb_peer openvdb_peer.cpp)
target_link_libraries(openvdb_peer PRIVATE OpenVDB::openvdb surfstream_io)
# Put it next to the `surfstream` binary so bench scripts find both in one build dir.
set_target_properties(openvdb_peer PROPERTIES RUNTIME_OUTPUT_DIRECTORY "${CMAKE_BINARY_DIR}")

# gen_xyz: streams a generated scene to a raw float32 .xyz file (inputs for bench_ooc.sh).
add_executable(gen_xyz gen_xyz.cpp)
target_link_libraries(gen_xyz PRIVATE surfstream_engine)
set_target_properties(gen_xyz PROPERTIES RUNTIME_OUTPUT_DIRECTORY "${CMAKE_BINARY_DIR}")

# quality: accuracy of a reconstructed frame (welded chunks) against the scene's analytic
# surface (bench/methods_table.sh drives it; see docs/methods.md).
add_executable(quality quality.cpp)
target_link_libraries(quality PRIVATE surfstream_io)
set_target_properties(quality PROPERTIES RUNTIME_OUTPUT_DIRECTORY "${CMAKE_BINARY_DIR}")

# bench/quality.py's tests (ctest): known-answer tests of every metric (quality_metrics.py) and
# `quality.py --quick` end to end. Debian's /usr/bin/python3 with python3-numpy / python3-scipy
# (scripts/quickstart.sh); without them the tests print SKIP and ctest reports them skipped.
if(SURFSTREAM_BUILD_TESTS)
  enable_testing()
  find_program(SURFSTREAM_PYTHON3 python3 PATHS /usr/bin NO_DEFAULT_PATH)
  if(NOT SURFSTREAM_PYTHON3)
    find_program(SURFSTREAM_PYTHON3 python3)
  endif()
  if(SURFSTREAM_PYTHON3)
    add_test(NAME bench_quality_metrics
             COMMAND ${SURFSTREAM_PYTHON3} ${CMAKE_SOURCE_DIR}/tests/bench/test_quality_metrics.py)
    add_test(NAME bench_quality_quick
             COMMAND ${SURFSTREAM_PYTHON3} ${CMAKE_SOURCE_DIR}/tests/bench/test_quality_quick.py
                     ${CMAKE_BINARY_DIR})
    set_tests_properties(bench_quality_metrics bench_quality_quick PROPERTIES
                         SKIP_REGULAR_EXPRESSION "SKIP:" TIMEOUT 300)
  else()
    add_test(NAME bench_quality_metrics COMMAND ${CMAKE_COMMAND} -E echo "SKIP: no python3")
    set_tests_properties(bench_quality_metrics PROPERTIES SKIP_REGULAR_EXPRESSION "SKIP:")
  endif()
endif()

# draco_sweep: bytes against encoder CPU for Draco settings on a real cache's chunks
# (docs/performance.md).
add_executable(draco_sweep draco_sweep.cpp)
target_link_libraries(draco_sweep PRIVATE surfstream_io)
set_target_properties(draco_sweep PROPERTIES RUNTIME_OUTPUT_DIRECTORY "${CMAKE_BINARY_DIR}")
