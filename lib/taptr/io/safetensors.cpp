#include "taptr/io/safetensors.h"

#include "taptr/io/atomic_file.h"

#include <cstdio>
#include <cstring>
#include <fstream>
#include <iterator>
#include <utility>
#include <vector>

#include <sys/stat.h>
#include <unistd.h>

#include "taptr/io/json.h"
#include "taptr/runtime/error.h"

namespace taptr {

namespace {

struct DtypeInfo {
  const char* name;
  torch::ScalarType type;
  size_t size;
};

const DtypeInfo kDtypes[] = {
    {"F64", torch::kFloat64, 8}, {"F32", torch::kFloat32, 4}, {"F16", torch::kFloat16, 2},
    {"BF16", torch::kBFloat16, 2}, {"I64", torch::kInt64, 8}, {"I32", torch::kInt32, 4},
    {"I16", torch::kInt16, 2},   {"I8", torch::kInt8, 1},     {"U8", torch::kUInt8, 1},
    {"BOOL", torch::kBool, 1},
};

const DtypeInfo* find_dtype(const std::string& name) {
  for (const auto& d : kDtypes)
    if (name == d.name) return &d;
  return nullptr;
}

// Headers larger than this are refused rather than parsed (real ones are < 1 MB).
constexpr uint64_t kMaxHeaderBytes = 100ull << 20;

}  // namespace

std::string safetensors_dtype_name(torch::ScalarType t) {
  for (const auto& d : kDtypes)
    if (d.type == t) return d.name;
  throw Error(std::string("dtype ") + c10::toString(t) + " cannot be stored in safetensors");
}

SafetensorsFile read_safetensors(const std::string& path) {
  auto fail = [&](const std::string& what) -> Error { return Error(path + ": " + what); };

  struct stat st;
  if (::stat(path.c_str(), &st) != 0) throw fail(std::string("cannot open: ") + std::strerror(errno));
  if (!S_ISREG(st.st_mode)) throw fail("cannot open: not a regular file");
  std::ifstream in(path, std::ios::binary | std::ios::ate);
  if (!in) throw fail(std::string("cannot open: ") + std::strerror(errno));
  const std::streamoff file_size = in.tellg();
  if (file_size < 8) throw fail("truncated: " + std::to_string(file_size) + " bytes, no header length");
  in.seekg(0);
  unsigned char len_bytes[8];
  in.read(reinterpret_cast<char*>(len_bytes), 8);
  if (!in) throw fail("read error in header length");
  uint64_t header_len = 0;
  for (int i = 7; i >= 0; --i) header_len = (header_len << 8) | len_bytes[i];
  if (header_len > kMaxHeaderBytes)
    throw fail("malformed: header length " + std::to_string(header_len) + " is implausible");
  if (header_len > static_cast<uint64_t>(file_size) - 8)
    throw fail("truncated: header of " + std::to_string(header_len) + " bytes but only " +
               std::to_string(file_size - 8) + " bytes follow");

  std::string header_text(header_len, '\0');
  in.read(&header_text[0], static_cast<std::streamsize>(header_len));
  if (!in) throw fail("read error in header");

  Json header;
  try {
    header = Json::parse(header_text);
  } catch (const JsonError& e) {
    throw fail(std::string("malformed header: ") + e.what());
  }
  if (!header.is_object()) throw fail("malformed header: not a JSON object");

  const uint64_t data_size = static_cast<uint64_t>(file_size) - 8 - header_len;
  std::vector<char> data(data_size);
  if (data_size > 0) {
    in.read(data.data(), static_cast<std::streamsize>(data_size));
    if (!in) throw fail("read error in tensor data");
  }

  SafetensorsFile out;
  // The byte ranges of the tensors read so far (begin -> end, name), to refuse
  // tensors that share bytes: the format forbids it, and a small file could
  // otherwise name the same data many times over and make the reader allocate
  // far more memory than the file holds.
  std::map<uint64_t, std::pair<uint64_t, const std::string*>> spans;
  for (const auto& kv : header.as_object()) {
    const std::string& name = kv.first;
    const Json& entry = kv.second;
    if (name == "__metadata__") {
      if (!entry.is_object()) throw fail("malformed header: __metadata__ is not an object");
      for (const auto& m : entry.as_object()) {
        if (!m.second.is_string()) throw fail("malformed header: metadata \"" + m.first + "\" is not a string");
        out.metadata[m.first] = m.second.as_string();
      }
      continue;
    }
    auto bad = [&](const std::string& what) { return fail("tensor \"" + name + "\": " + what); };
    try {
      if (!entry.is_object()) throw bad("header entry is not an object");
      if (!entry.contains("dtype") || !entry.contains("shape") || !entry.contains("data_offsets"))
        throw bad("header entry lacks dtype, shape or data_offsets");
      const DtypeInfo* dt = find_dtype(entry.at("dtype").as_string());
      if (!dt) throw bad("unsupported dtype \"" + entry.at("dtype").as_string() + "\"");
      std::vector<int64_t> shape;
      uint64_t numel = 1;
      // The product of the dimensions with 0 counted as 1: bounded too, as an
      // empty tensor of [0, 2^40, 2^40] would overflow LibTorch's strides.
      uint64_t extent = 1;
      for (const auto& d : entry.at("shape").as_array()) {
        int64_t v = d.as_int();
        if (v < 0 || v > (int64_t(1) << 40)) throw bad("bad dimension " + std::to_string(v));
        shape.push_back(v);
        // Check before multiplying so the product cannot wrap around.
        const uint64_t factor = v == 0 ? 1 : static_cast<uint64_t>(v);
        if (extent > (uint64_t(1) << 40) / factor) throw bad("implausible number of elements");
        extent *= factor;
        numel *= static_cast<uint64_t>(v);
      }
      const auto& offs = entry.at("data_offsets").as_array();
      if (offs.size() != 2) throw bad("data_offsets must have 2 entries");
      int64_t begin = offs[0].as_int(), end = offs[1].as_int();
      if (begin < 0 || end < begin) throw bad("bad data_offsets");
      if (static_cast<uint64_t>(end) > data_size)
        throw bad("truncated: data ends at " + std::to_string(end) + " but the file holds " +
                  std::to_string(data_size) + " data bytes");
      if (static_cast<uint64_t>(end - begin) != numel * dt->size)
        throw bad("data_offsets span " + std::to_string(end - begin) + " bytes, shape and dtype need " +
                  std::to_string(numel * dt->size));
      if (end > begin) {
        const uint64_t b = static_cast<uint64_t>(begin), e = static_cast<uint64_t>(end);
        auto next = spans.lower_bound(b);
        if (next != spans.end() && next->first < e)
          throw bad("data_offsets overlap those of tensor \"" + *next->second.second + "\"");
        if (next != spans.begin() && std::prev(next)->second.first > b)
          throw bad("data_offsets overlap those of tensor \"" + *std::prev(next)->second.second + "\"");
        spans.emplace(b, std::make_pair(e, &name));
      }
      torch::Tensor t = torch::empty(shape, torch::TensorOptions().dtype(dt->type));
      if (numel > 0) std::memcpy(t.data_ptr(), data.data() + begin, static_cast<size_t>(end - begin));
      out.tensors[name] = t;
    } catch (const JsonError& e) {
      throw bad(std::string("malformed header entry: ") + e.what());
    }
  }
  return out;
}

void write_safetensors(const std::string& path, const std::map<std::string, torch::Tensor>& tensors,
                       const std::map<std::string, std::string>& metadata) {
  Json header = Json::object();
  if (!metadata.empty()) {
    Json meta = Json::object();
    for (const auto& kv : metadata) meta[kv.first] = Json(kv.second);
    header["__metadata__"] = meta;
  }
  std::vector<torch::Tensor> blobs;
  int64_t offset = 0;
  for (const auto& kv : tensors) {  // std::map: sorted by name
    if (kv.first == "__metadata__") throw Error(path + ": \"__metadata__\" is not a valid tensor name");
    torch::Tensor t = kv.second.detach().to(torch::kCPU).contiguous();
    Json entry = Json::object();
    try {
      entry["dtype"] = Json(safetensors_dtype_name(t.scalar_type()));
    } catch (const Error& e) {
      throw Error(path + ": tensor \"" + kv.first + "\": " + e.what());
    }
    Json shape = Json::array();
    for (int64_t d : t.sizes()) shape.push_back(Json(d));
    entry["shape"] = shape;
    const int64_t nbytes = static_cast<int64_t>(t.numel() * t.element_size());
    Json offs = Json::array();
    offs.push_back(Json(offset));
    offs.push_back(Json(offset + nbytes));
    entry["data_offsets"] = offs;
    header[kv.first] = entry;
    offset += nbytes;
    blobs.push_back(t);
  }
  std::string text = header.dump();
  while (text.size() % 8 != 0) text += ' ';

  write_file_atomically(path, [&](std::ostream& out) {
    uint64_t n = text.size();
    unsigned char len_bytes[8];
    for (int i = 0; i < 8; ++i) len_bytes[i] = static_cast<unsigned char>(n >> (8 * i));
    out.write(reinterpret_cast<const char*>(len_bytes), 8);
    out.write(text.data(), static_cast<std::streamsize>(text.size()));
    for (const auto& t : blobs)
      out.write(static_cast<const char*>(t.data_ptr()), static_cast<std::streamsize>(t.numel() * t.element_size()));
  });
}

}  // namespace taptr
