# The atlas packer (issue 4) lands here: standard C++ only, plus an optional .cu path.
