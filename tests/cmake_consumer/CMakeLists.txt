# A CMake project that uses an installed libmaritime_roi (tests/c_examples.rs builds it
# against a temporary prefix): the C++ example linked to the shared and to the static
# library through the package's imported targets.
cmake_minimum_required(VERSION 3.13)
project(maritime_roi_consumer CXX)
find_package(maritime_roi 0.2 REQUIRED)
set(example "${CMAKE_CURRENT_LIST_DIR}/../../c_examples/example.cpp")
add_executable(example_shared "${example}")
target_link_libraries(example_shared PRIVATE maritime_roi::maritime_roi)
add_executable(example_static "${example}")
target_link_libraries(example_static PRIVATE maritime_roi::maritime_roi_static)
