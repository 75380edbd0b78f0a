# SPDX-License-Identifier: BSD-3-Clause
# The layering rule, checked (ctest `layering`): a layer's sources and
# headers include ballchain headers of its own layer and of the layers below
# it only. Run: cmake -DSOURCE_DIR=<repo> -P cmake/check_layers.cmake
#
cmake_minimum_required(VERSION 3.22)

# Layers and what each may include (docs/architecture.md):
set(allowed_model       model)
set(allowed_setup       model setup)
set(allowed_simulation  model setup simulation)
set(allowed_calibration model setup calibration)
set(allowed_analysis    model setup simulation calibration analysis)
set(allowed_wire        wire)
set(allowed_io          wire io)
set(allowed_lcm         model setup wire io lcm)
set(allowed_server      model setup wire io lcm server)
# The simulated hardware of sim/ (MLX90393s, the firmware in simavr): the
# model, the setup, the simulation, the wire; not the host's io, lcm or
# server, nor the programs' support. Above the libraries: the programs
# (apps/, ballchain_simavr_board included) and the Python module (the core
# layers only: it binds ballchain::core, never the host layers).
set(allowed_sim         model setup simulation wire sim)
set(allowed_apps        model setup simulation calibration analysis wire io lcm server sim apps)
set(allowed_python      model setup simulation calibration analysis)
set(layers model setup simulation calibration analysis wire io lcm server sim apps python)

# Where each layer's code lives.
set(dir_wire ${SOURCE_DIR}/firmware/ballchain_board/src/wire)
set(dir_apps ${SOURCE_DIR}/apps)
set(dir_python ${SOURCE_DIR}/python/src)
set(dir_sim ${SOURCE_DIR}/sim)
foreach(layer ${layers})
  if(NOT DEFINED dir_${layer})
    set(dir_${layer} ${SOURCE_DIR}/src/${layer})
  endif()
endforeach()

# Which layer owns each header that can be included as "ballchain/...".
foreach(layer ${layers})
  if(EXISTS ${dir_${layer}}/include)
    file(GLOB_RECURSE headers RELATIVE ${dir_${layer}}/include ${dir_${layer}}/include/*.hpp ${dir_${layer}}/include/*.h)
    foreach(h ${headers})
      set(owner_${h} ${layer})
    endforeach()
  endif()
endforeach()
# sim/ and apps/common have no include/ folder: their headers are included
# by bare name ("simavr_board.hpp", "app_support.hpp").
foreach(layer sim apps)
  set(bare_dir ${dir_${layer}})
  if(layer STREQUAL "apps")
    set(bare_dir ${dir_apps}/common)
  endif()
  file(GLOB bare_headers RELATIVE ${bare_dir} ${bare_dir}/*.hpp)
  foreach(h ${bare_headers})
    set(owner_${h} ${layer})
  endforeach()
endforeach()
set(owner_ballchain/wire.h wire)  # the build tree's forwarding header
set(owner_ballchain/version.hpp model)  # generated (cmake/version.hpp.in) into the model's include path

set(violations "")
set(checked 0)
foreach(layer ${layers})
  if(NOT EXISTS ${dir_${layer}})
    continue()
  endif()
  file(GLOB_RECURSE files ${dir_${layer}}/*.hpp ${dir_${layer}}/*.h ${dir_${layer}}/*.cpp ${dir_${layer}}/*.c)
  foreach(f ${files})
    math(EXPR checked "${checked} + 1")
    file(STRINGS ${f} lines REGEX "^[ \t]*#[ \t]*include[ \t]*[\"<]")
    foreach(line ${lines})
      string(REGEX REPLACE "^[ \t]*#[ \t]*include[ \t]*[\"<]([^\">]+)[\">].*" "\\1" header "${line}")
      if(NOT header MATCHES "^ballchain/")
        # a bare name is checked when it is one of sim/'s or apps/common's
        # headers; any other is the file's own folder's or a library's
        if(NOT DEFINED owner_${header})
          continue()
        endif()
      elseif(NOT DEFINED owner_${header})
        # generated LCM message headers (ballchain/*_t.hpp) belong to lcm
        if(header MATCHES "^ballchain/[a-z_]+_t\\.hpp$")
          set(owner_${header} lcm)
        else()
          list(APPEND violations "${f}: includes ${header}, which no layer owns")
          continue()
        endif()
      endif()
      set(owner ${owner_${header}})
      if(NOT owner IN_LIST allowed_${layer})
        file(RELATIVE_PATH rel ${SOURCE_DIR} ${f})
        list(APPEND violations "${rel} (layer ${layer}) includes ${header} of layer ${owner}")
      endif()
    endforeach()
  endforeach()
endforeach()

# The model needs Eigen and Ceres' TinySolver headers only.
file(GLOB_RECURSE model_files ${dir_model}/*.hpp ${dir_model}/*.cpp)
foreach(f ${model_files})
  file(STRINGS ${f} lines REGEX "^[ \t]*#[ \t]*include[ \t]*<(yaml-cpp|ceres|glog|lcm)/")
  foreach(line ${lines})
    if(NOT line MATCHES "<ceres/tiny_solver")
      file(RELATIVE_PATH rel ${SOURCE_DIR} ${f})
      list(APPEND violations "${rel} (layer model) includes a library the model must not need: ${line}")
    endif()
  endforeach()
endforeach()

if(violations)
  list(JOIN violations "\n  " text)
  message(FATAL_ERROR "layering: a lower layer includes a higher one:\n  ${text}")
endif()
message(STATUS "layering: ${checked} files, every include points down or sideways within its layer")
