cmake_minimum_required(VERSION 3.18)
project(gpsafe LANGUAGES C CXX)

set(CMAKE_CXX_STANDARD 17)
set(CMAKE_CXX_STANDARD_REQUIRED ON)
set(CMAKE_POSITION_INDEPENDENT_CODE ON)
if(NOT CMAKE_BUILD_TYPE)
  set(CMAKE_BUILD_TYPE Release)
endif()

option(GPSAFE_BUILD_TESTS "Build the C++ tests (ctest)" OFF)
option(GPSAFE_NATIVE_ARCH "Optimise for this CPU (-march=native); turn off for portable wheels" OFF)

find_program(CCACHE_PROGRAM ccache)
if(CCACHE_PROGRAM AND NOT CMAKE_CXX_COMPILER_LAUNCHER)
  set(CMAKE_CXX_COMPILER_LAUNCHER ${CCACHE_PROGRAM})
endif()

find_package(Eigen3 3.3 CONFIG REQUIRED)
find_package(SUNDIALS CONFIG REQUIRED)

add_library(gpsafe_core STATIC cpp/src/kernels.cpp cpp/src/cholesky.cpp cpp/src/gp.cpp
                               cpp/src/compiled_function.cpp cpp/src/cvode_plant.cpp cpp/src/episode.cpp
                               cpp/src/interrupt.cpp)
target_include_directories(gpsafe_core PUBLIC ${CMAKE_CURRENT_SOURCE_DIR}/cpp/include)
target_link_libraries(gpsafe_core PUBLIC Eigen3::Eigen SUNDIALS::cvode_shared SUNDIALS::nvecserial_shared
                                         SUNDIALS::sunmatrixdense_shared SUNDIALS::sunlinsoldense_shared
                                         SUNDIALS::sunnonlinsolfixedpoint_shared
                                         ${CMAKE_DL_LIBS})
target_compile_options(gpsafe_core PUBLIC -Wall -Wextra)
if(GPSAFE_NATIVE_ARCH)
  target_compile_options(gpsafe_core PUBLIC -march=native)
endif()

if(SKBUILD OR GPSAFE_BUILD_PYTHON)
  find_package(Python COMPONENTS Interpreter Development.Module REQUIRED)
  find_package(pybind11 CONFIG REQUIRED)
  pybind11_add_module(_core cpp/bindings/module.cpp)
  target_link_libraries(_core PRIVATE gpsafe_core)
  install(TARGETS _core LIBRARY DESTINATION gpsafe)
  # the conic solver's C, compiled at run time into every filter and episode policy (conic.py reads it)
  install(FILES cpp/conic/conic_ipm.c cpp/conic/conic_ipm.h DESTINATION gpsafe/control/program)
  install(FILES fmus/fmi2_wrapper.c fmus/fmi2_common.h fmus/fmi2_controller.c DESTINATION gpsafe/fmu/c)  # FMU export works from an installed wheel
  # provenance: the source commit and dirty flag of this build (gpsafe.provenance reads them)
  find_package(Git QUIET)
  set(GPSAFE_COMMIT "unknown")
  set(GPSAFE_DIRTY "None")
  if(GIT_FOUND)
    execute_process(COMMAND ${GIT_EXECUTABLE} rev-parse HEAD WORKING_DIRECTORY ${CMAKE_CURRENT_SOURCE_DIR}
                    OUTPUT_VARIABLE _commit OUTPUT_STRIP_TRAILING_WHITESPACE RESULT_VARIABLE _rc ERROR_QUIET)
    if(_rc EQUAL 0 AND _commit)
      set(GPSAFE_COMMIT "${_commit}")
      execute_process(COMMAND ${GIT_EXECUTABLE} status --porcelain --untracked-files=no
                      WORKING_DIRECTORY ${CMAKE_CURRENT_SOURCE_DIR} OUTPUT_VARIABLE _status ERROR_QUIET)
      if(_status)
        set(GPSAFE_DIRTY "True")
      else()
        set(GPSAFE_DIRTY "False")
      endif()
    endif()
  endif()
  string(TIMESTAMP GPSAFE_BUILD_TIME "%Y-%m-%dT%H:%M:%SZ" UTC)
  file(WRITE ${CMAKE_CURRENT_BINARY_DIR}/_build_info.py
       "\"\"\"Written by CMake when the package was built (see gpsafe.provenance).\"\"\"\n\n"
       "COMMIT = \"${GPSAFE_COMMIT}\"\nDIRTY = ${GPSAFE_DIRTY}\nBUILT = \"${GPSAFE_BUILD_TIME}\"\n")
  install(FILES ${CMAKE_CURRENT_BINARY_DIR}/_build_info.py DESTINATION gpsafe)
endif()

if(GPSAFE_BUILD_TESTS)
  enable_testing()
  find_package(doctest CONFIG REQUIRED)
  add_library(gpsafe_test_model MODULE cpp/tests/oscillator_model.c)  # a model in CasADi's calling convention
  add_executable(gpsafe_cpp_tests cpp/tests/main.cpp cpp/tests/test_kernels.cpp cpp/tests/test_cholesky.cpp
                                  cpp/tests/test_gp.cpp cpp/tests/test_cvode_plant.cpp)
  target_link_libraries(gpsafe_cpp_tests PRIVATE gpsafe_core doctest::doctest)
  target_compile_definitions(gpsafe_cpp_tests PRIVATE GPSAFE_TEST_MODEL="$<TARGET_FILE:gpsafe_test_model>")
  add_dependencies(gpsafe_cpp_tests gpsafe_test_model)
  add_executable(gpsafe_conic_tests cpp/tests/test_conic_ipm.c)  # the plain-C conic solver, closed forms
  target_include_directories(gpsafe_conic_tests PRIVATE ${CMAKE_CURRENT_SOURCE_DIR}/cpp/conic)
  target_compile_options(gpsafe_conic_tests PRIVATE -Wall -Wextra)
  target_link_libraries(gpsafe_conic_tests PRIVATE m)
  add_test(NAME gpsafe_conic_tests COMMAND gpsafe_conic_tests)
  include(${doctest_DIR}/doctest.cmake OPTIONAL RESULT_VARIABLE DOCTEST_CMAKE)
  if(DOCTEST_CMAKE)
    doctest_discover_tests(gpsafe_cpp_tests)
  else()
    add_test(NAME gpsafe_cpp_tests COMMAND gpsafe_cpp_tests)
  endif()
endif()
