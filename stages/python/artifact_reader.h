// read_artifact(path): every attribute and dataset of a zsnav HDF5 file as
// Python objects (NumPy arrays; float16 read as float32), by HDF5's own
// type classes, so it reads any artifact without knowing its schema.
#pragma once

#include <pybind11/pybind11.h>

#include <string>

namespace zsnav::python {

pybind11::dict ReadArtifact(const std::string& path);

}  // namespace zsnav::python
