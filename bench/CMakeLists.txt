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
