# ifg_warp: ahead-of-time (AOT) kernel bundle + test registration.
#
# No C/C++ compiler is needed: Warp compiles the kernels itself (its bundled Clang/LLVM for the CPU,
# NVRTC for CUDA cubins; no GPU needed at build time).
#
#   cmake -S . -B build -DPython3_EXECUTABLE=/path/to/venv/bin/python   # python with ifg_warp installed
#   cmake --build build              # -> build/aot/{manifest.json, wp_*.o, wp_*.sm80.cubin, wp_*.sm90.cubin}
#   (cd build && ctest --output-on-failure)  # every test file (the full suite); ctest -L quick: a 1-minute subset
#   cmake --install build            # -> <ifg_warp package>/kernels/aot, loaded at start-up without JIT
#
# Options: -DIFG_WARP_CUDA_ARCHS="80;90" (empty: CPU only), -DIFG_WARP_AOT_CPU=OFF,
#          -DIFG_WARP_AOT_INSTALL_DIR=<dir> (then run with IFG_WARP_AOT_DIR=<dir>),
#          -DIFG_WARP_QUICK_TESTS="test_objects;..." (the ctest entries labelled quick).
cmake_minimum_required(VERSION 3.19)  # file(REAL_PATH)
project(ifg_warp VERSION 0.1.0 LANGUAGES NONE)

find_package(Python3 3.11 REQUIRED COMPONENTS Interpreter)

set(IFG_WARP_CUDA_ARCHS "80;90" CACHE STRING "CUDA compute capabilities to build cubins for (empty: none)")
option(IFG_WARP_AOT_CPU "Build the portable CPU objects" ON)
option(IFG_WARP_TEST_WITH_AOT "Run the ctest suite with the freshly built bundle (IFG_WARP_AOT_DIR)" ON)

# The bundle is built from the ifg_warp package that this Python imports (editable install of this
# tree, normally). Ask it where its kernel package lives; that is also where the bundle is installed.
execute_process(
  COMMAND "${Python3_EXECUTABLE}" -c
          "import importlib.util as u, warp; s = u.find_spec('ifg_warp.kernels'); print(list(s.submodule_search_locations)[0])"
  OUTPUT_VARIABLE IFG_WARP_KERNEL_PKG_DIR
  ERROR_VARIABLE _ifg_err
  RESULT_VARIABLE _ifg_rc
  OUTPUT_STRIP_TRAILING_WHITESPACE)
if(NOT _ifg_rc EQUAL 0)
  message(FATAL_ERROR
    "${Python3_EXECUTABLE} cannot import ifg_warp.kernels and warp: install the package first "
    "(pip install -e ${CMAKE_SOURCE_DIR}) or pass -DPython3_EXECUTABLE=<venv>/bin/python.\n${_ifg_err}")
endif()
file(REAL_PATH "${IFG_WARP_KERNEL_PKG_DIR}" _pkg_real)
file(REAL_PATH "${CMAKE_SOURCE_DIR}/kernels" _src_real)
if(NOT _pkg_real STREQUAL _src_real)
  message(WARNING
    "ifg_warp.kernels of ${Python3_EXECUTABLE} is ${IFG_WARP_KERNEL_PKG_DIR}, not this source tree: "
    "the bundle is built from (and its manifest pins) that installed copy.")
endif()
set(IFG_WARP_AOT_INSTALL_DIR "${IFG_WARP_KERNEL_PKG_DIR}/aot" CACHE STRING
    "Where 'cmake --install' puts the bundle (absolute, or relative to CMAKE_INSTALL_PREFIX; default: the package's kernels/aot, found automatically)")

# ---------------------------------------------------------------------------------------------
# AOT bundle: re-run whenever a kernel module, the builder or the loader changes.
set(IFG_WARP_AOT_DIR "${CMAKE_BINARY_DIR}/aot")
set(IFG_WARP_WARP_CACHE "${CMAKE_BINARY_DIR}/warp_cache")
set(IFG_WARP_AOT_MANIFEST "${IFG_WARP_AOT_DIR}/manifest.json")
file(GLOB IFG_WARP_KERNEL_SOURCES CONFIGURE_DEPENDS "${CMAKE_SOURCE_DIR}/kernels/*.py")

set(_aot_args --out "${IFG_WARP_AOT_DIR}")
if(IFG_WARP_AOT_CPU)
  list(APPEND _aot_args --cpu)
endif()
if(IFG_WARP_CUDA_ARCHS)
  list(APPEND _aot_args --cuda-arch ${IFG_WARP_CUDA_ARCHS})
endif()
if(NOT IFG_WARP_AOT_CPU AND NOT IFG_WARP_CUDA_ARCHS)
  message(FATAL_ERROR "Nothing to build: IFG_WARP_AOT_CPU is OFF and IFG_WARP_CUDA_ARCHS is empty")
endif()

add_custom_command(
  OUTPUT "${IFG_WARP_AOT_MANIFEST}"
  COMMAND "${CMAKE_COMMAND}" -E env "WARP_CACHE_PATH=${IFG_WARP_WARP_CACHE}" IFG_WARP_NO_AOT=1
          "${Python3_EXECUTABLE}" "${CMAKE_SOURCE_DIR}/scripts/build_aot.py" ${_aot_args}
  DEPENDS ${IFG_WARP_KERNEL_SOURCES}
          "${CMAKE_SOURCE_DIR}/scripts/build_aot.py"
          "${CMAKE_SOURCE_DIR}/ifg_warp/runtime/aot.py"
          "${CMAKE_SOURCE_DIR}/ifg_warp/runtime/aot_build.py"
          "${CMAKE_SOURCE_DIR}/ifg_warp/runtime/warp_init.py"
  WORKING_DIRECTORY "${CMAKE_SOURCE_DIR}"
  COMMENT "AOT-compiling Warp kernel modules of ifg_warp.kernels (cpu=${IFG_WARP_AOT_CPU}, sm=${IFG_WARP_CUDA_ARCHS})"
  VERBATIM)
add_custom_target(aot ALL DEPENDS "${IFG_WARP_AOT_MANIFEST}")

# Install: drop the previous bundle's files first (names carry content hashes), then copy.
install(CODE "
  set(_dest \"${IFG_WARP_AOT_INSTALL_DIR}\")
  if(NOT IS_ABSOLUTE \"\${_dest}\")
    set(_dest \"\${CMAKE_INSTALL_PREFIX}/\${_dest}\")
  endif()
  file(GLOB _old \"\$ENV{DESTDIR}\${_dest}/wp_*\" \"\$ENV{DESTDIR}\${_dest}/manifest.json\")
  if(_old)
    file(REMOVE \${_old})
  endif()
")
install(DIRECTORY "${IFG_WARP_AOT_DIR}/" DESTINATION "${IFG_WARP_AOT_INSTALL_DIR}"
        FILES_MATCHING PATTERN "wp_*" PATTERN "manifest.json")

# ---------------------------------------------------------------------------------------------
# Tests: one ctest per tests/test_*.py, run with pytest; kernel cache inside the build dir.
# Label "quick": a few files whose kernels all come from the bundle (SDF, rendering, region votes; no
# Newton or MuJoCo Warp kernels to JIT), about a minute on 2 CPU cores (ctest -L quick); every entry
# has the label "full", the whole pytest suite. Test files that need an optional extra
# (torch, transformers) skip themselves when it is not installed.
set(IFG_WARP_QUICK_TESTS "test_builtin_objects;test_dexgraspbench;test_objects;test_regions;test_render" CACHE STRING
    "ctest entries (test file names without .py) labelled 'quick'")
enable_testing()
execute_process(COMMAND "${Python3_EXECUTABLE}" -c "import pytest"
                RESULT_VARIABLE _ifg_no_pytest OUTPUT_QUIET ERROR_QUIET)
if(NOT _ifg_no_pytest EQUAL 0)
  message(WARNING
    "${Python3_EXECUTABLE} has no pytest: the ctest entries will fail until it is installed "
    "(pip install -e \".[test]\"; \".[dev]\" adds the optional packages some tests need, else they skip).")
endif()
file(GLOB IFG_WARP_TEST_FILES CONFIGURE_DEPENDS "${CMAKE_SOURCE_DIR}/tests/test_*.py")
# a plain ".[test]" install lacks the optional extras: their tests (marker "extras", tests/conftest.py) are left out
set(_test_env "WARP_CACHE_PATH=${IFG_WARP_WARP_CACHE}")
if(IFG_WARP_TEST_WITH_AOT)
  list(APPEND _test_env "IFG_WARP_AOT_DIR=${IFG_WARP_AOT_DIR}")
endif()
foreach(_test_file IN LISTS IFG_WARP_TEST_FILES)
  get_filename_component(_test_name "${_test_file}" NAME_WE)
  add_test(NAME "${_test_name}"
           COMMAND "${Python3_EXECUTABLE}" -m pytest "${_test_file}" -q -p no:cacheprovider -m "not extras"
           WORKING_DIRECTORY "${CMAKE_SOURCE_DIR}")
  set(_labels full)
  if(_test_name IN_LIST IFG_WARP_QUICK_TESTS)
    list(APPEND _labels quick)
  endif()
  # pytest's exit code 5 (no test ran: a file that skips itself whole, e.g. without torch, or whose tests are all
  # "extras") -> ctest "skipped"
  set_tests_properties("${_test_name}" PROPERTIES ENVIRONMENT "${_test_env}" TIMEOUT 1800 LABELS "${_labels}"
                       SKIP_RETURN_CODE 5)
endforeach()
foreach(_quick IN LISTS IFG_WARP_QUICK_TESTS)
  if(NOT EXISTS "${CMAKE_SOURCE_DIR}/tests/${_quick}.py")
    message(FATAL_ERROR "IFG_WARP_QUICK_TESTS names ${_quick}, but tests/${_quick}.py does not exist")
  endif()
endforeach()
