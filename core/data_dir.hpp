// Where the shipped data (hand models, the detector's networks, the default
// camera) is found at run time, for the executable, the Python module and
// programs linking the installed library. In this order:
//   1. the environment variable DIGITEYES_DATA, when set (a folder holding models/);
//   2. the source tree's data/, for programs and modules inside the build
//      tree that made the library (build/app/digiteyes, the tests);
//   3. share/digiteyes of the install prefix the running module or program
//      sits in: PREFIX/lib/python3/dist-packages/MODULE.so, PREFIX/bin/PROGRAM
//      (so `cmake --install build --prefix P` works wherever P is);
//   4. the install data folder compiled in (CMAKE_INSTALL_FULL_DATADIR/digiteyes
//      of the configured prefix), for other programs linking an install there.
// A program elsewhere linking an install in another prefix sets DIGITEYES_DATA
// (or passes the folder itself: the CMake package's digiteyes_DATA_DIR,
// pkg-config's `pkgdatadir`). Any thread.
#pragma once

#include <string>

namespace digiteyes {

// The data folder by the rules above; throws InputError naming what was tried
// when none holds models/full-hand.yaml (DIGITEYES_DATA is taken as given).
std::string dataDir();
// `relative` inside dataDir().
std::string dataPath(const std::string& relative);
// The full hand model, dataPath("models/full-hand.yaml").
std::string defaultModelPath();

}  // namespace digiteyes
