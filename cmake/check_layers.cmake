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
# Above the libraries: the programs, the Python module (the core layers
# only: it binds ballchain::core, never the host layers) and the simulated
# boards of sim/ (the model, the setup, the wire; not the host's io, lcm or
# server).
set(allowed_apps        model setup simulation calibration analysis wire io lcm server)
set(allowed_python      model setup simulation calibration analysis)
set(allowed_sim         model setup simulation wire)
set(layers model setup simulation calibration analysis wire io lcm server apps python sim)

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
    file(STRINGS ${f} lines REGEX "^[ \t]*#[ \t]*include[ \t]*[\"<]ballchain/")
    foreach(line ${lines})
      string(REGEX REPLACE "^[ \t]*#[ \t]*include[ \t]*[\"<]([^\">]+)[\">].*" "\\1" header "${line}")
      if(NOT DEFINED owner_${header})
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
