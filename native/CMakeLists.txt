# The compiled per-tick numerics (sim_bridge._native), built by scikit-build-core at
# `pip install` against Pinocchio's C++ library from the `pin` wheel (cmeel prefix) and
# Eigen from `cmeel-eigen`. The Python implementation stays the reference.
cmake_minimum_required(VERSION 3.18...3.31)
project(freeflyer_native LANGUAGES NONE)
include(CheckLanguage)
check_language(CXX)
if(NOT CMAKE_CXX_COMPILER)
  message(FATAL_ERROR "no C++ compiler found: install Debian's build-essential (apt install build-essential)")
endif()
enable_language(CXX)

if(NOT CMAKE_BUILD_TYPE)
  set(CMAKE_BUILD_TYPE Release)   # -O3 -DNDEBUG: Eigen's assertions double the cost
endif()
set(CMAKE_CXX_STANDARD 17)
set(CMAKE_CXX_STANDARD_REQUIRED ON)

find_package(Python 3.11 REQUIRED COMPONENTS Interpreter Development.Module)
execute_process(COMMAND "${Python_EXECUTABLE}" -m cmeel cmake
                OUTPUT_VARIABLE CMEEL_PREFIX OUTPUT_STRIP_TRAILING_WHITESPACE
                RESULT_VARIABLE cmeel_status ERROR_QUIET)
if(NOT cmeel_status EQUAL 0)
  message(FATAL_ERROR "cannot find the cmeel prefix (python -m cmeel cmake): install the pinned `pin` wheel first")
endif()
list(APPEND CMAKE_PREFIX_PATH "${CMEEL_PREFIX}")
find_package(pinocchio REQUIRED CONFIG)
execute_process(COMMAND "${Python_EXECUTABLE}" -m nanobind --cmake_dir
                OUTPUT_VARIABLE nanobind_ROOT OUTPUT_STRIP_TRAILING_WHITESPACE)
find_package(nanobind CONFIG REQUIRED)

# One module per layer, both named _native: sim_bridge._native (the plant) and
# flight._native (the flight kernels). NOMINSIZE: nanobind would build with -Os.
function(freeflyer_module target package)
  nanobind_add_module(${target} NB_STATIC NOMINSIZE ${ARGN})
  set_target_properties(${target} PROPERTIES OUTPUT_NAME _native
                        LIBRARY_OUTPUT_DIRECTORY ${CMAKE_BINARY_DIR}/${package}
                        # libpinocchio_default.so lives in site-packages/cmeel.prefix/lib
                        INSTALL_RPATH "$ORIGIN/../cmeel.prefix/lib")
  target_link_libraries(${target} PRIVATE pinocchio::pinocchio_default)
  install(TARGETS ${target} LIBRARY DESTINATION ${package})
endfunction()

freeflyer_module(plant_native sim_bridge plant.cpp sensors.cpp)
freeflyer_module(flight_native flight flight_module.cpp flight_dynamics.cpp flight_observer.cpp
                 flight_isolation.cpp flight_fdir.cpp flight_controller.cpp flight_allocation.cpp
                 nnls.cpp flight_estimators.cpp)
