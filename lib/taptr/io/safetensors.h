// safetensors files: an 8-byte little-endian header length, a JSON header
// (dtype, shape, data_offsets per tensor, optional "__metadata__" string map),
// then the raw little-endian tensor data.
#pragma once

#include <torch/torch.h>

#include <map>
#include <string>

namespace taptr {

struct SafetensorsFile {
  std::map<std::string, std::string> metadata;
  std::map<std::string, torch::Tensor> tensors;  // CPU, contiguous, stored dtype
};

// Reads and validates the whole file. Throws taptr::Error naming the file
// (and the tensor) on a truncated file, a malformed header or bad offsets.
SafetensorsFile read_safetensors(const std::string& path);

// Writes tensors sorted by name; the file appears atomically (temporary file
// renamed into place), so a failed write leaves nothing at `path`.
void write_safetensors(const std::string& path, const std::map<std::string, torch::Tensor>& tensors,
                       const std::map<std::string, std::string>& metadata = {});

// "F32", "F16", ... for a torch dtype; throws for dtypes safetensors lacks.
std::string safetensors_dtype_name(torch::ScalarType t);

}  // namespace taptr
