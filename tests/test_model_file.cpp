// File formats: the JSON parser/writer, safetensors reading and writing
// (round trips and corrupted files), model files (validation of tensors
// against the config, dtypes, aliased heads, configs) and TAP clips. Every
// error must be a taptr::Error (JsonError for the bare parser) whose message
// names the file and, where there is one, the tensor, key or query row.
#include <chrono>
#include <clocale>
#include <cmath>
#include <cstdint>
#include <cstdio>
#include <cstring>
#include <functional>
#include <initializer_list>
#include <limits>
#include <map>
#include <string>
#include <vector>

#include <dirent.h>
#include <sys/stat.h>
#include <unistd.h>

#include "taptr/io/config.h"
#include "taptr/io/json.h"
#include "taptr/io/model_file.h"
#include "taptr/io/safetensors.h"
#include "taptr/io/tap_clip.h"
#include "taptr/runtime/cpu_kernels.h"
#include "taptr/runtime/error.h"
#include "taptr/runtime/threads.h"
#include "test_common.h"
#include "test_configs.h"

using namespace taptr;

namespace {

bool verbose() { return std::getenv("TAPTR_TEST_VERBOSE") != nullptr; }

// Runs f and returns the message of the taptr::Error it throws. Fails the
// test (outside the catch block: Check's NOFORK mode longjmps) if f returns
// normally or throws anything else.
std::string expect_error(const char* what, const std::function<void()>& f) {
  std::string msg, other;
  bool got_error = false, got_other = false;
  try {
    f();
  } catch (const Error& e) {
    got_error = true;
    msg = e.what();
  } catch (const std::exception& e) {
    got_other = true;
    other = e.what();
  } catch (...) {
    got_other = true;
    other = "(not a std::exception)";
  }
  ck_assert_msg(!got_other, "%s: threw an exception that is not a taptr::Error: %s", what, other.c_str());
  ck_assert_msg(got_error, "%s: did not throw", what);
  if (verbose()) std::fprintf(stderr, "[%s] %s\n", what, msg.c_str());
  return msg;
}

// The same for the bare JSON parser, which throws JsonError.
std::string expect_json_error(const std::string& text) {
  std::string msg, other;
  bool got_error = false, got_other = false;
  try {
    Json::parse(text);
  } catch (const JsonError& e) {
    got_error = true;
    msg = e.what();
  } catch (const std::exception& e) {
    got_other = true;
    other = e.what();
  }
  ck_assert_msg(!got_other, "parse(%s): threw something else than JsonError: %s", text.c_str(), other.c_str());
  ck_assert_msg(got_error, "parse(%s): did not throw", text.c_str());
  if (verbose()) std::fprintf(stderr, "[json %s] %s\n", text.c_str(), msg.c_str());
  return msg;
}

void expect_has(const std::string& msg, std::initializer_list<std::string> parts) {
  for (const auto& p : parts)
    ck_assert_msg(std::strstr(msg.c_str(), p.c_str()) != nullptr, "message \"%s\" does not contain \"%s\"", msg.c_str(),
                  p.c_str());
}

bool exists(const std::string& path) {
  struct stat st;
  return ::stat(path.c_str(), &st) == 0;
}

std::vector<std::string> list_dir(const std::string& dir) {
  std::vector<std::string> out;
  DIR* d = ::opendir(dir.c_str());
  ck_assert_msg(d != nullptr, "cannot list %s", dir.c_str());
  while (dirent* e = ::readdir(d)) {
    std::string n = e->d_name;
    if (n != "." && n != "..") out.push_back(n);
  }
  ::closedir(d);
  return out;
}

void write_bytes(const std::string& path, const std::string& bytes) {
  // A new file each time: truncating one that has data makes ext4 flush it
  // on close (auto_da_alloc), which costs milliseconds per write.
  std::remove(path.c_str());
  FILE* f = std::fopen(path.c_str(), "wb");
  ck_assert_msg(f != nullptr, "cannot create %s", path.c_str());
  if (!bytes.empty()) ck_assert(std::fwrite(bytes.data(), 1, bytes.size(), f) == bytes.size());
  ck_assert(std::fclose(f) == 0);
}

std::string read_bytes(const std::string& path) {
  FILE* f = std::fopen(path.c_str(), "rb");
  ck_assert_msg(f != nullptr, "cannot open %s", path.c_str());
  std::string out;
  char buf[65536];
  size_t n;
  while ((n = std::fread(buf, 1, sizeof buf, f)) > 0) out.append(buf, n);
  std::fclose(f);
  return out;
}

std::string le64(uint64_t v) {
  std::string s(8, '\0');
  for (int i = 0; i < 8; ++i) s[i] = static_cast<char>((v >> (8 * i)) & 0xff);
  return s;
}

// A safetensors file by hand: length prefix (the header's length unless
// given), header text, data bytes.
std::string st_bytes(const std::string& header, const std::string& data, int64_t header_len = -1) {
  return le64(header_len < 0 ? header.size() : static_cast<uint64_t>(header_len)) + header + data;
}

bool bit_identical(const torch::Tensor& a, const torch::Tensor& b) {
  if (a.scalar_type() != b.scalar_type() || a.sizes() != b.sizes()) return false;
  auto ca = a.contiguous(), cb = b.contiguous();
  const size_t n = static_cast<size_t>(ca.numel() * ca.element_size());
  return n == 0 || std::memcmp(ca.data_ptr(), cb.data_ptr(), n) == 0;
}

// The reference weights, read once; tests copy the map and replace entries
// with new tensors (never modify the cached ones in place).
const SafetensorsFile& fixture_weights() {
  static SafetensorsFile f = read_safetensors(taptr_test::fixture("tiny-r18.weights.safetensors"));
  return f;
}

// A state_dict entry (parameter or buffer) of a model, undefined if absent.
torch::Tensor state_tensor(TaptrModel& m, const std::string& name) {
  auto params = m->named_parameters(true);
  if (const auto* p = params.find(name)) return *p;
  auto bufs = m->named_buffers(true);
  if (const auto* b = bufs.find(name)) return *b;
  return torch::Tensor();
}

std::vector<std::pair<std::string, torch::Tensor>> state_entries(TaptrModel& m) {
  std::vector<std::pair<std::string, torch::Tensor>> out;
  for (const auto& p : m->named_parameters(true)) out.emplace_back(p.key(), p.value());
  for (const auto& b : m->named_buffers(true)) out.emplace_back(b.key(), b.value());
  return out;
}

// Writes a (modified) weights file into the test's scratch directory.
std::string write_weights(const std::string& test, const SafetensorsFile& f) {
  const std::string path = taptr_test::scratch_dir("model-file/" + test) + "/weights.safetensors";
  write_safetensors(path, f.tensors, f.metadata);
  return path;
}

// load_model_file of a modified weights file must fail; returns the message
// (checked to name the file) and removes the file.
std::string model_load_error(const std::string& test, const SafetensorsFile& f) {
  const std::string path = write_weights(test, f);
  std::string msg = expect_error(test.c_str(), [&] { load_model_file(path); });
  expect_has(msg, {path});
  std::remove(path.c_str());
  return msg;
}

SafetensorsFile with_config(const std::function<void(Json&)>& edit) {
  SafetensorsFile f = fixture_weights();
  Json c = Json::parse(f.metadata.at("taptr.config"));
  edit(c);
  f.metadata["taptr.config"] = c.dump();
  return f;
}

}  // namespace

// ---------------------------------------------------------------- JSON

TAPTR_TEST_IN("json", test_json_round_trip) {
  Json inner = Json::object();
  inner["pi"] = Json(3.141592653589793);
  inner["neg"] = Json(-17);
  inner["big"] = Json(int64_t(1) << 52);
  inner["tiny"] = Json(1.5e-300);
  inner["list"] = Json::array();
  inner["list"].push_back(Json(true));
  inner["list"].push_back(Json(false));
  inner["list"].push_back(Json());
  inner["list"].push_back(Json("x"));
  Json nested = Json::array();
  nested.push_back(Json::array());
  nested.push_back(Json::object());
  Json deep = Json::array();
  deep.push_back(Json(1));
  Json deeper = Json::array();
  deeper.push_back(deep);
  nested.push_back(deeper);
  Json root = Json::object();
  root["inner"] = inner;
  root["nested"] = nested;
  root["text"] = Json(std::string("quote \" backslash \\ newline \n tab \t ctrl \x01 utf8 \xc3\xbc slash /"));
  root[""] = Json("empty key");

  const std::string text = root.dump();
  Json back = Json::parse(text);
  ck_assert_msg(back == root, "round trip changed the value: %s -> %s", text.c_str(), back.dump().c_str());
  const std::string redumped = back.dump();
  ck_assert_str_eq(redumped.c_str(), text.c_str());
  ck_assert(back.at("inner").at("pi").as_number() == 3.141592653589793);
  ck_assert(back.at("inner").at("big").as_int() == (int64_t(1) << 52));
  ck_assert(back.at("inner").at("tiny").as_number() == 1.5e-300);
  ck_assert(back.at("inner").at("list").size() == 4);
  ck_assert(back.at("inner").at("list").as_array()[2].is_null());
  ck_assert(back.at("nested").as_array()[2].as_array()[0].as_array()[0].as_int() == 1);

  // Escapes and whitespace of other writers parse to the same values.
  Json esc = Json::parse(" { \"a\" : [ 1 , 2.5e1 , -0.5 ] ,\n\t\"u\" : \"\\u00fc\\ud83d\\ude00\\/\\\"\" } ");
  ck_assert(esc.at("a").as_array()[1].as_number() == 25);
  ck_assert(esc.at("a").as_array()[2].as_number() == -0.5);
  ck_assert_str_eq(esc.at("u").as_string().c_str(), "\xc3\xbc\xf0\x9f\x98\x80/\"");

  // Typed accessors reject mismatches.
  bool threw = false;
  try {
    (void)back.at("inner").at("pi").as_int();
  } catch (const JsonError&) {
    threw = true;
  }
  ck_assert_msg(threw, "as_int accepted 3.14159");
  threw = false;
  try {
    (void)back.at("text").as_number();
  } catch (const JsonError&) {
    threw = true;
  }
  ck_assert_msg(threw, "as_number accepted a string");
}
END_TEST

TAPTR_TEST_IN("json", test_json_trailing_comma) {
  expect_has(expect_json_error("{\"a\": 1,}"), {"JSON error at byte 8", "string key"});
  expect_has(expect_json_error("[1, 2,]"), {"JSON error at byte 6"});
}
END_TEST

TAPTR_TEST_IN("json", test_json_unterminated_string) {
  expect_has(expect_json_error("\"abc"), {"unterminated string"});
  expect_has(expect_json_error("{\"key\": \"value}"), {"unterminated string"});
  expect_has(expect_json_error("\"ends in a backslash \\"), {"unterminated"});
}
END_TEST

TAPTR_TEST_IN("json", test_json_duplicate_key) {
  expect_has(expect_json_error("{\"a\": 1, \"b\": {\"a\": 2}, \"a\": 3}"), {"duplicate key", "\"a\""});
}
END_TEST

TAPTR_TEST_IN("json", test_json_bad_escape) {
  expect_has(expect_json_error("\"bad \\q escape\""), {"bad escape"});
  expect_has(expect_json_error("\"\\u12g4\""), {"\\u escape"});
  expect_has(expect_json_error("\"\\u12\""), {"\\u escape"});
  expect_has(expect_json_error("\"\\ud800\""), {"surrogate"});  // unpaired high surrogate
  expect_has(expect_json_error("\"\\ud800\\u0041\""), {"surrogate"});
}
END_TEST

TAPTR_TEST_IN("json", test_json_other_malformed) {
  expect_json_error("");
  expect_json_error("   ");
  expect_json_error("{} {}");
  expect_json_error("{a: 1}");
  expect_json_error("{\"a\" 1}");
  expect_json_error("[1 2]");
  expect_json_error("1.");
  expect_json_error("-");
  expect_json_error(".5");
  expect_json_error("+1");
  expect_json_error("1e");
  expect_json_error("tru");
  expect_json_error("NaN");
  expect_json_error("'single'");
  expect_json_error("\"tab\tinside\"");
  expect_json_error(std::string("\"a\0b\"", 5));
  expect_has(expect_json_error(std::string(1000, '[')), {"nesting too deep"});  // not a stack overflow
}
END_TEST

TAPTR_TEST_IN("locale", test_json_numbers_ignore_locale) {
  // Numbers are read and written as in the "C" locale whatever LC_NUMERIC
  // is: an application hosting the element may set one with a decimal
  // comma, under which strtod read 0.6 as 0 and printf wrote 0,25.
  bool comma = false;
  for (const char* l : {"de_DE.UTF-8", "fr_FR.UTF-8", "nl_NL.UTF-8", "ru_RU.UTF-8", "it_IT.UTF-8"})
    if (std::setlocale(LC_NUMERIC, l)) {
      comma = true;
      break;
    }
  const double x = Json::parse("[0.6]").as_array()[0].as_number();
  const std::string text = Json(0.25).dump();
  std::setlocale(LC_NUMERIC, "C");
  if (!comma)
    taptr_test::skip("test_json_numbers_ignore_locale: no locale with a decimal comma installed (de_DE, fr_FR, "
                     "nl_NL, ru_RU, it_IT): numbers were read and written in the C locale only");
  ck_assert(x == 0.6);
  ck_assert_str_eq(text.c_str(), "0.25");
}
END_TEST

// ---------------------------------------------------------------- safetensors

TAPTR_TEST_IN("safetensors", test_safetensors_round_trip) {
  const std::string dir = taptr_test::scratch_dir("model-file/st-round-trip");
  const std::string path = dir + "/all-dtypes.safetensors";
  torch::manual_seed(7);
  std::map<std::string, torch::Tensor> tensors;
  auto f32 = torch::randn({3, 5});
  f32[0][0] = std::numeric_limits<float>::quiet_NaN();
  f32[0][1] = -0.0f;
  f32[0][2] = std::numeric_limits<float>::infinity();
  f32[0][3] = std::numeric_limits<float>::denorm_min();
  tensors["f32"] = f32;
  tensors["f16"] = torch::randn({7}).to(torch::kFloat16);
  tensors["bf16"] = torch::randn({2, 3, 4}).to(torch::kBFloat16);
  tensors["u8"] = torch::randint(0, 256, {2, 5}).to(torch::kUInt8);
  auto i32 = torch::randint(-1000, 1000, {4, 4}).to(torch::kInt32);
  i32[0][0] = std::numeric_limits<int32_t>::min();
  i32[0][1] = std::numeric_limits<int32_t>::max();
  tensors["i32"] = i32;
  tensors["i64"] = torch::tensor({std::numeric_limits<int64_t>::min(), int64_t(-1), std::numeric_limits<int64_t>::max()},
                                 torch::kInt64);
  tensors["bool"] = torch::tensor({true, false, false, true, true}, torch::kBool);
  tensors["scalar"] = torch::tensor(2.5f);
  tensors["empty"] = torch::zeros({0, 3});
  tensors["transposed"] = torch::arange(12, torch::kFloat32).reshape({3, 4}).t();  // not contiguous
  std::map<std::string, std::string> meta = {
      {"a", "1"}, {"json", "{\"x\": [1, 2]}"}, {"odd", "quote \" newline \n tab \t \xc3\xbc"}, {"", "empty key"}};
  write_safetensors(path, tensors, meta);

  // Layout: 8-byte LE header length, a multiple of 8, a JSON object header,
  // tensors packed in name order, nothing after the last one.
  const std::string bytes = read_bytes(path);
  ck_assert_uint_ge(bytes.size(), 8);
  uint64_t header_len = 0;
  for (int i = 7; i >= 0; --i) header_len = (header_len << 8) | static_cast<unsigned char>(bytes[i]);
  ck_assert_msg(header_len % 8 == 0, "header length %llu is not a multiple of 8", (unsigned long long)header_len);
  ck_assert_uint_le(8 + header_len, bytes.size());
  const std::string header_text = bytes.substr(8, header_len);
  ck_assert(header_text[0] == '{');
  Json header = Json::parse(header_text);
  int64_t expect_begin = 0;
  for (const auto& kv : header.as_object()) {
    if (kv.first == "__metadata__") continue;
    const auto& offs = kv.second.at("data_offsets").as_array();
    ck_assert_msg(offs[0].as_int() == expect_begin, "tensor %s starts at %lld, expected %lld", kv.first.c_str(),
                  (long long)offs[0].as_int(), (long long)expect_begin);
    expect_begin = offs[1].as_int();
  }
  ck_assert_uint_eq(8 + header_len + static_cast<uint64_t>(expect_begin), bytes.size());
  ck_assert_str_eq(header.at("bf16").at("dtype").as_string().c_str(), "BF16");
  ck_assert_str_eq(header.at("bool").at("dtype").as_string().c_str(), "BOOL");

  SafetensorsFile back = read_safetensors(path);
  ck_assert_uint_eq(back.tensors.size(), tensors.size());
  for (const auto& kv : tensors) {
    auto it = back.tensors.find(kv.first);
    ck_assert_msg(it != back.tensors.end(), "tensor %s not read back", kv.first.c_str());
    ck_assert_msg(it->second.is_contiguous(), "tensor %s is not contiguous", kv.first.c_str());
    ck_assert_msg(bit_identical(it->second, kv.second.contiguous()), "tensor %s changed (%s %s vs %s %s)",
                  kv.first.c_str(), c10::toString(it->second.scalar_type()), c10::str(it->second.sizes()).c_str(),
                  c10::toString(kv.second.scalar_type()), c10::str(kv.second.sizes()).c_str());
  }
  ck_assert(back.metadata == meta);

  // Without metadata there is no __metadata__ entry; an empty map round-trips.
  const std::string path2 = dir + "/no-meta.safetensors";
  write_safetensors(path2, {{"x", torch::ones({2})}});
  {
    const std::string b2 = read_bytes(path2);
    uint64_t len2 = 0;
    for (int i = 7; i >= 0; --i) len2 = (len2 << 8) | static_cast<unsigned char>(b2[i]);
    ck_assert(!Json::parse(b2.substr(8, len2)).contains("__metadata__"));
  }
  ck_assert(read_safetensors(path2).metadata.empty());
  const std::string path3 = dir + "/nothing.safetensors";
  write_safetensors(path3, {});
  SafetensorsFile none = read_safetensors(path3);
  ck_assert(none.tensors.empty() && none.metadata.empty());

  const std::string bf16_name = safetensors_dtype_name(torch::kBFloat16);
  ck_assert_str_eq(bf16_name.c_str(), "BF16");
  expect_error("dtype name of complex", [] { safetensors_dtype_name(torch::kComplexFloat); });
}
END_TEST

namespace {

// Writes `bytes` as a .safetensors file in a scratch directory of its own;
// read_safetensors must throw a taptr::Error naming the file and `parts`.
void expect_corrupt(const std::string& name, const std::string& bytes, std::initializer_list<std::string> parts) {
  const std::string path = taptr_test::scratch_dir("model-file/corrupt-" + name) + "/bad.safetensors";
  write_bytes(path, bytes);
  std::string msg = expect_error(name.c_str(), [&] { read_safetensors(path); });
  expect_has(msg, {path});
  expect_has(msg, parts);
}

std::string one_tensor(const std::string& entry) { return "{\"t\": " + entry + "}"; }
const std::string kEightBytes(8, '\0');  // data of 2 x F32

}  // namespace

TAPTR_TEST_IN("safetensors", test_safetensors_empty_file) { expect_corrupt("empty", "", {"truncated", "0 bytes"}); }
END_TEST

TAPTR_TEST_IN("safetensors", test_safetensors_five_bytes) {
  expect_corrupt("five-bytes", std::string("\x08\0\0\0\0", 5), {"truncated", "5 bytes"});
}
END_TEST

TAPTR_TEST_IN("safetensors", test_safetensors_header_beyond_file) {
  expect_corrupt("header-beyond-file", st_bytes("{}      ", "", 1000), {"truncated", "header of 1000 bytes", "8 bytes follow"});
  expect_corrupt("header-implausible", st_bytes("{}      ", "", int64_t(1) << 62), {"header length", "implausible"});
}
END_TEST

TAPTR_TEST_IN("safetensors", test_safetensors_header_not_json) {
  expect_corrupt("header-not-json", st_bytes("not json at all!", ""), {"malformed header", "JSON error"});
  expect_corrupt("header-trailing-garbage", st_bytes("{}  xx  ", ""), {"malformed header", "trailing"});
}
END_TEST

TAPTR_TEST_IN("safetensors", test_safetensors_header_json_array) {
  expect_corrupt("header-array", st_bytes("[1, 2, 3]       ", ""), {"not a JSON object"});
  expect_corrupt("header-string", st_bytes("\"text\"  ", ""), {"not a JSON object"});
  expect_corrupt("entry-array", st_bytes(one_tensor("[1]"), ""), {"\"t\"", "not an object"});
  expect_corrupt("metadata-array", st_bytes("{\"__metadata__\": [\"a\"]}", ""), {"__metadata__", "not an object"});
  expect_corrupt("metadata-number", st_bytes("{\"__metadata__\": {\"k\": 1}}", ""), {"\"k\"", "not a string"});
}
END_TEST

TAPTR_TEST_IN("safetensors", test_safetensors_entry_without_data_offsets) {
  expect_corrupt("no-data-offsets", st_bytes(one_tensor("{\"dtype\": \"F32\", \"shape\": [2]}"), kEightBytes),
                 {"\"t\"", "data_offsets"});
  expect_corrupt("no-dtype", st_bytes(one_tensor("{\"shape\": [2], \"data_offsets\": [0, 8]}"), kEightBytes),
                 {"\"t\"", "dtype"});
  expect_corrupt("three-offsets",
                 st_bytes(one_tensor("{\"dtype\": \"F32\", \"shape\": [2], \"data_offsets\": [0, 8, 8]}"), kEightBytes),
                 {"\"t\"", "data_offsets", "2 entries"});
  expect_corrupt("reversed-offsets",
                 st_bytes(one_tensor("{\"dtype\": \"F32\", \"shape\": [0], \"data_offsets\": [8, 0]}"), kEightBytes),
                 {"\"t\"", "data_offsets"});
  expect_corrupt("negative-offsets",
                 st_bytes(one_tensor("{\"dtype\": \"U8\", \"shape\": [8], \"data_offsets\": [-8, 0]}"), kEightBytes),
                 {"\"t\"", "data_offsets"});
  expect_corrupt("string-offsets",
                 st_bytes(one_tensor("{\"dtype\": \"F32\", \"shape\": [2], \"data_offsets\": [\"0\", 8]}"), kEightBytes),
                 {"\"t\"", "malformed header entry"});
}
END_TEST

TAPTR_TEST_IN("safetensors", test_safetensors_unknown_dtype) {
  expect_corrupt("unknown-dtype",
                 st_bytes(one_tensor("{\"dtype\": \"F8_E4M3X\", \"shape\": [2], \"data_offsets\": [0, 2]}"), kEightBytes),
                 {"\"t\"", "unsupported dtype", "\"F8_E4M3X\""});
  expect_corrupt("number-dtype", st_bytes(one_tensor("{\"dtype\": 4, \"shape\": [2], \"data_offsets\": [0, 8]}"), kEightBytes),
                 {"\"t\"", "malformed header entry"});
}
END_TEST

TAPTR_TEST_IN("safetensors", test_safetensors_data_past_end) {
  const std::string dir = taptr_test::scratch_dir("model-file/corrupt-truncated-data");
  const std::string path = dir + "/cut.safetensors";
  write_safetensors(path, {{"a", torch::ones({4})}, {"b", torch::arange(6, torch::kInt64)}});
  struct stat st;
  ck_assert(::stat(path.c_str(), &st) == 0);
  ck_assert(read_safetensors(path).tensors.size() == 2);
  ck_assert_int_eq(::truncate(path.c_str(), st.st_size - 5), 0);
  expect_has(expect_error("truncated data", [&] { read_safetensors(path); }),
             {path, "tensor \"b\"", "truncated", "data ends at 64", "59 data bytes"});
  // Offsets past the end of a hand-written file.
  expect_corrupt("offsets-past-end",
                 st_bytes(one_tensor("{\"dtype\": \"F32\", \"shape\": [4], \"data_offsets\": [0, 16]}"), kEightBytes),
                 {"\"t\"", "truncated", "16", "8 data bytes"});
}
END_TEST

TAPTR_TEST_IN("safetensors", test_safetensors_span_mismatch) {
  expect_corrupt("span-too-small",
                 st_bytes(one_tensor("{\"dtype\": \"F32\", \"shape\": [2], \"data_offsets\": [0, 4]}"), kEightBytes),
                 {"\"t\"", "span 4 bytes", "need 8"});
  expect_corrupt("span-too-large",
                 st_bytes(one_tensor("{\"dtype\": \"F16\", \"shape\": [2], \"data_offsets\": [0, 8]}"), kEightBytes),
                 {"\"t\"", "span 8 bytes", "need 4"});
  expect_corrupt("span-zero-dim",
                 st_bytes(one_tensor("{\"dtype\": \"I64\", \"shape\": [3, 0], \"data_offsets\": [0, 8]}"), kEightBytes),
                 {"\"t\"", "span 8 bytes", "need 0"});
}
END_TEST

TAPTR_TEST_IN("safetensors", test_safetensors_negative_shape) {
  expect_corrupt("negative-shape",
                 st_bytes(one_tensor("{\"dtype\": \"F32\", \"shape\": [-2], \"data_offsets\": [0, 8]}"), kEightBytes),
                 {"\"t\"", "bad dimension -2"});
  expect_corrupt("fractional-shape",
                 st_bytes(one_tensor("{\"dtype\": \"F32\", \"shape\": [2.5], \"data_offsets\": [0, 8]}"), kEightBytes),
                 {"\"t\"", "not an integer"});
  expect_corrupt("shape-not-array",
                 st_bytes(one_tensor("{\"dtype\": \"F32\", \"shape\": 2, \"data_offsets\": [0, 8]}"), kEightBytes),
                 {"\"t\"", "malformed header entry"});
  expect_corrupt("huge-shape",
                 st_bytes(one_tensor("{\"dtype\": \"U8\", \"shape\": [1099511627776, 2], \"data_offsets\": [0, 0]}"), ""),
                 {"\"t\"", "implausible"});
}
END_TEST

TAPTR_TEST_IN("safetensors", test_safetensors_not_a_file) {
  const std::string dir = taptr_test::scratch_dir("model-file/corrupt-not-a-file");
  const std::string missing = dir + "/no-such-file.safetensors";
  expect_has(expect_error("missing file", [&] { read_safetensors(missing); }), {missing, "cannot open"});
  expect_has(expect_error("directory", [&] { read_safetensors(dir); }), {dir});
}
END_TEST

// Every truncation of a small valid file is an error, and single-byte changes
// anywhere in its header give a taptr::Error or a valid file, never a crash or
// another exception.
TAPTR_TEST_IN("safetensors", test_safetensors_mutations) {
  const std::string dir = taptr_test::scratch_dir("model-file/st-mutations");
  const std::string good = dir + "/good.safetensors";
  write_safetensors(good,
                    {{"a", torch::ones({2, 3})}, {"b", torch::arange(5, torch::kInt64)}, {"c", torch::zeros({3}, torch::kUInt8)}},
                    {{"k", "v"}});
  const std::string bytes = read_bytes(good);
  const std::string path = dir + "/mutated.safetensors";
  for (size_t n = 0; n < bytes.size(); ++n) {
    write_bytes(path, bytes.substr(0, n));
    const std::string what = "truncated to " + std::to_string(n) + " bytes";
    expect_has(expect_error(what.c_str(), [&] { read_safetensors(path); }), {path});
  }
  uint64_t header_len = 0;
  for (int i = 7; i >= 0; --i) header_len = (header_len << 8) | static_cast<unsigned char>(bytes[i]);
  const char values[] = {'0', '9', '-', '"', '}', ']', ',', ' ', '\\', '\xff', '\0', 'e'};
  int ok = 0, errors = 0;
  for (size_t pos = 0; pos < 8 + header_len; ++pos) {
    for (char v : values) {
      if (bytes[pos] == v) continue;
      std::string m = bytes;
      m[pos] = v;
      write_bytes(path, m);
      std::string other;
      bool bad_exception = false;
      try {
        read_safetensors(path);
        ++ok;
      } catch (const Error& e) {
        ++errors;
        if (!std::strstr(e.what(), path.c_str())) {
          bad_exception = true;
          other = std::string("message without the path: ") + e.what();
        }
      } catch (const std::exception& e) {
        bad_exception = true;
        other = e.what();
      }
      ck_assert_msg(!bad_exception, "byte %zu set to 0x%02x: %s", pos, static_cast<unsigned char>(v), other.c_str());
    }
  }
  ck_assert_int_gt(errors, 0);
  if (verbose()) std::fprintf(stderr, "[mutations] %d read, %d errors\n", ok, errors);
}
END_TEST

TAPTR_TEST_IN("safetensors", test_safetensors_writer_atomic) {
  const std::string dir = taptr_test::scratch_dir("model-file/st-writer");
  // Into a directory that does not exist: an error naming the path, nothing written.
  const std::string nowhere = dir + "/no-such-dir/out.safetensors";
  expect_has(expect_error("write into a missing directory", [&] { write_safetensors(nowhere, {{"a", torch::ones({3})}}); }),
             {nowhere});
  ck_assert(!exists(nowhere));
  ck_assert(!exists(dir + "/no-such-dir"));
  ck_assert_uint_eq(list_dir(dir).size(), 0);

  // Overwriting replaces the file as a whole (a new inode): a reader that
  // opened the old file keeps reading the old, complete contents.
  const std::string path = dir + "/model.safetensors";
  write_safetensors(path, {{"a", torch::arange(1000, torch::kFloat32)}}, {{"version", "1"}});
  const std::string old_bytes = read_bytes(path);
  struct stat st_old, st_new;
  ck_assert(::stat(path.c_str(), &st_old) == 0);
  FILE* reader = std::fopen(path.c_str(), "rb");
  ck_assert(reader != nullptr);
  write_safetensors(path, {{"b", torch::ones({2}, torch::kInt32)}}, {{"version", "2"}});
  ck_assert(::stat(path.c_str(), &st_new) == 0);
  ck_assert_msg(st_old.st_ino != st_new.st_ino, "the file was rewritten in place, not replaced");
  std::string seen;
  char buf[4096];
  size_t n;
  while ((n = std::fread(buf, 1, sizeof buf, reader)) > 0) seen.append(buf, n);
  std::fclose(reader);
  ck_assert_msg(seen == old_bytes, "an open reader saw %zu bytes of a changed file", seen.size());
  SafetensorsFile now = read_safetensors(path);
  ck_assert(now.tensors.size() == 1 && now.tensors.count("b") == 1);
  ck_assert_str_eq(now.metadata.at("version").c_str(), "2");
  ck_assert_uint_eq(list_dir(dir).size(), 1);  // no temporary left behind

  // A failed overwrite leaves the previous file untouched and no temporary.
  const std::string before = read_bytes(path);
  expect_has(expect_error("tensor named __metadata__",
                          [&] { write_safetensors(path, {{"__metadata__", torch::ones({1})}}); }),
             {path, "__metadata__"});
  expect_error("complex tensor", [&] { write_safetensors(path, {{"z", torch::zeros({2}, torch::kComplexFloat)}}); });
  ck_assert(read_bytes(path) == before);
  ck_assert_uint_eq(list_dir(dir).size(), 1);
}
END_TEST

// ---------------------------------------------------------------- model files

TAPTR_TEST_IN("model-file", test_model_fixture_loads_exactly) {
  const std::string path = taptr_test::fixture("tiny-r18.weights.safetensors");
  TaptrModel model = load_model_file(path);
  ck_assert(!model->is_training());
  const SafetensorsFile& f = fixture_weights();
  auto entries = state_entries(model);
  ck_assert_uint_eq(entries.size(), 319);
  ck_assert_uint_eq(f.tensors.size(), 319);
  for (const auto& e : entries) {
    auto it = f.tensors.find(e.first);
    ck_assert_msg(it != f.tensors.end(), "model entry %s is not in the file", e.first.c_str());
    ck_assert_msg(it->second.scalar_type() == torch::kFloat16, "%s is not F16 in the fixture", e.first.c_str());
    ck_assert_msg(e.second.scalar_type() == torch::kFloat32, "%s is not float32 in the model", e.first.c_str());
    ck_assert_msg(torch::equal(e.second, it->second.to(torch::kFloat32)), "%s differs from the file", e.first.c_str());
  }
  // Spot checks by hand (F16 -> F32 is exact).
  auto level_embed = state_tensor(model, "transformer.level_embed");
  auto file_level_embed = f.tensors.at("transformer.level_embed");
  ck_assert(level_embed.sizes() == torch::IntArrayRef({4, 64}));
  for (int64_t i : {0, 1, 63, 100, 255}) {
    const float ours = level_embed.view(-1)[i].item<float>();
    const float ref = static_cast<float>(file_level_embed.view(-1)[i].item<c10::Half>());
    ck_assert_msg(ours == ref, "level_embed[%lld] = %.9g, file %.9g", (long long)i, ours, ref);
  }
  ck_assert(torch::equal(state_tensor(model, "backbone.0.body.bn1.running_var"),
                         f.tensors.at("backbone.0.body.bn1.running_var").to(torch::kFloat32)));
  ck_assert(torch::equal(state_tensor(model, "bbox_embed.2.layers.2.weight"),
                         state_tensor(model, "transformer.decoder.bbox_embed.2.layers.2.weight")));
  // The config comes from taptr.config.
  const ModelConfig& c = model->config();
  ck_assert_str_eq(c.backbone.c_str(), "resnet18");
  ck_assert_int_eq(c.hidden_dim, 64);
  ck_assert_int_eq(c.dec_layers, 3);
  ck_assert_int_eq(c.nheads, 4);
  ck_assert(c.to_json() == ModelConfig::from_json_text(f.metadata.at("taptr.config"), "fixture").to_json());
}
END_TEST

TAPTR_TEST_IN("model-file", test_model_bf16_weights) {
  SafetensorsFile f = fixture_weights();
  int64_t changed = 0;
  for (auto& kv : f.tensors) {
    auto bf = kv.second.to(torch::kBFloat16);
    changed += (bf.to(torch::kFloat32) != kv.second.to(torch::kFloat32)).sum().item<int64_t>();
    kv.second = bf;
  }
  ck_assert_msg(changed > 0, "BF16 rounding changed nothing: the test would not see the conversion");
  const std::string path = write_weights("bf16", f);
  TaptrModel model = load_model_file(path);
  for (const auto& e : state_entries(model))
    ck_assert_msg(torch::equal(e.second, f.tensors.at(e.first).to(torch::kFloat32)), "%s differs from the BF16 values",
                  e.first.c_str());
  std::remove(path.c_str());
}
END_TEST

TAPTR_TEST_IN("model-file", test_model_f32_f64_weights) {
  for (auto dtype : {torch::kFloat32, torch::kFloat64}) {
    SafetensorsFile f = fixture_weights();
    for (auto& kv : f.tensors) kv.second = kv.second.to(dtype);
    const std::string path = write_weights("f32-f64", f);
    TaptrModel model = load_model_file(path);
    for (const auto& e : state_entries(model)) {
      ck_assert(e.second.scalar_type() == torch::kFloat32);
      ck_assert_msg(torch::equal(e.second, fixture_weights().tensors.at(e.first).to(torch::kFloat32)),
                    "%s differs after %s conversion", e.first.c_str(), c10::toString(dtype));
    }
    std::remove(path.c_str());
  }
}
END_TEST

TAPTR_TEST_IN("model-file", test_model_missing_tensor) {
  SafetensorsFile f = fixture_weights();
  f.tensors.erase("transformer.decoder.layers.1.linear1.weight");
  expect_has(model_load_error("missing", f),
             {"\"transformer.decoder.layers.1.linear1.weight\"", "missing", "[128, 64]"});
  // One of an aliased pair missing is missing too.
  f = fixture_weights();
  f.tensors.erase("transformer.decoder.class_embed.1.bias");
  expect_has(model_load_error("missing-alias", f), {"\"transformer.decoder.class_embed.1.bias\"", "missing", "[3]"});
}
END_TEST

TAPTR_TEST_IN("model-file", test_model_unexpected_tensor) {
  SafetensorsFile f = fixture_weights();
  f.tensors["transformer.decoder.layers.0.extra_scale"] = torch::ones({5});
  expect_has(model_load_error("unexpected", f), {"\"transformer.decoder.layers.0.extra_scale\"", "unexpected", "[5]"});
  // Checkpoint-style buffers the model does not have are unexpected too.
  f = fixture_weights();
  f.tensors["backbone.0.body.bn1.num_batches_tracked"] = torch::zeros({}, torch::kInt64);
  expect_has(model_load_error("unexpected-int", f), {"\"backbone.0.body.bn1.num_batches_tracked\"", "unexpected"});
}
END_TEST

TAPTR_TEST_IN("model-file", test_model_misshaped_tensor) {
  SafetensorsFile f = fixture_weights();
  f.tensors["transformer.level_embed"] = torch::zeros({4, 65}, torch::kFloat16);
  expect_has(model_load_error("misshaped", f), {"\"transformer.level_embed\"", "[4, 65]", "[4, 64]"});
  // Same number of values, other shape.
  f = fixture_weights();
  f.tensors["transformer.decoder.layers.0.corr_fuser.0.weight"] =
      fixture_weights().tensors.at("transformer.decoder.layers.0.corr_fuser.0.weight").reshape({260, 64}).clone();
  expect_has(model_load_error("transposed", f),
             {"\"transformer.decoder.layers.0.corr_fuser.0.weight\"", "[260, 64]", "[64, 260]"});
}
END_TEST

TAPTR_TEST_IN("model-file", test_model_non_finite) {
  SafetensorsFile f = fixture_weights();
  auto t = f.tensors.at("transformer.encoder.layers.1.linear2.weight").clone();
  t.view(-1)[17] = std::numeric_limits<float>::quiet_NaN();
  f.tensors["transformer.encoder.layers.1.linear2.weight"] = t;
  expect_has(model_load_error("nan", f), {"\"transformer.encoder.layers.1.linear2.weight\"", "non-finite"});

  f = fixture_weights();
  auto u = f.tensors.at("backbone.0.body.layer3.0.bn2.running_var").clone();
  u.view(-1)[3] = std::numeric_limits<float>::infinity();
  f.tensors["backbone.0.body.layer3.0.bn2.running_var"] = u;
  expect_has(model_load_error("inf", f), {"\"backbone.0.body.layer3.0.bn2.running_var\"", "non-finite"});

  // An F64 value beyond the float32 range becomes +Inf: non-finite too.
  f = fixture_weights();
  auto w = f.tensors.at("transformer.decoder.query_updater.0.bias").to(torch::kFloat64);
  w[0] = 1e300;
  f.tensors["transformer.decoder.query_updater.0.bias"] = w;
  expect_has(model_load_error("f64-overflow", f), {"\"transformer.decoder.query_updater.0.bias\"", "non-finite"});
}
END_TEST

TAPTR_TEST_IN("model-file", test_model_int_dtype) {
  SafetensorsFile f = fixture_weights();
  f.tensors["input_proj.2.0.weight"] = torch::zeros({64, 256, 1, 1}, torch::kInt32);
  expect_has(model_load_error("i32", f), {"\"input_proj.2.0.weight\"", "I32"});
  f = fixture_weights();
  f.tensors["transformer.level_embed"] = torch::zeros({4, 64}, torch::kBool);
  expect_has(model_load_error("bool", f), {"\"transformer.level_embed\"", "BOOL"});
}
END_TEST

TAPTR_TEST_IN("model-file", test_model_config_hidden_dim_mismatch) {
  SafetensorsFile f = with_config([](Json& c) { c["hidden_dim"] = Json(128); });
  expect_has(model_load_error("hidden-dim-128", f),
             {"tensor \"transformer.level_embed\"", "[4, 64]", "does not match the config", "[4, 128]"});
  f = with_config([](Json& c) { c["backbone"] = Json("resnet34"); });
  expect_has(model_load_error("resnet34", f), {"tensor \"backbone.0.body.layer1.2.", "missing", "taptr.config"});
}
END_TEST

TAPTR_TEST_IN("model-file", test_model_config_dec_layers_mismatch) {
  SafetensorsFile f = with_config([](Json& c) { c["dec_layers"] = Json(4); });
  expect_has(model_load_error("dec-layers-4", f), {"tensor \"transformer.decoder.layers.3.", "missing", "taptr.config"});
  // Fewer layers than the file: the tensors of layer 2 are unexpected.
  f = with_config([](Json& c) { c["dec_layers"] = Json(2); });
  expect_has(model_load_error("dec-layers-2", f), {"tensor \"", ".2.", "unexpected", "taptr.config"});
}
END_TEST

TAPTR_TEST_IN("model-file", test_model_config_missing) {
  SafetensorsFile f = fixture_weights();
  f.metadata.erase("taptr.config");
  expect_has(model_load_error("no-config", f), {"not a TAPTR model file", "\"taptr.config\"", "missing"});
}
END_TEST

TAPTR_TEST_IN("model-file", test_model_config_malformed_json) {
  SafetensorsFile f = fixture_weights();
  f.metadata["taptr.config"] = "{\"backbone\": \"resnet18\", \"hidden_dim\": 64,}";
  expect_has(model_load_error("malformed-config", f), {"is not valid JSON", "byte"});
  f.metadata["taptr.config"] = "[\"resnet18\"]";
  expect_has(model_load_error("config-array", f), {"model config must be a JSON object"});
  f.metadata["taptr.config"] = "";
  expect_has(model_load_error("config-empty", f), {"is not valid JSON"});
}
END_TEST

TAPTR_TEST_IN("model-file", test_model_config_unknown_key) {
  SafetensorsFile f = with_config([](Json& c) { c["hidden_dimension"] = Json(64); });
  expect_has(model_load_error("unknown-key", f), {"unknown model config key", "\"hidden_dimension\""});
}
END_TEST

TAPTR_TEST_IN("model-file", test_model_config_invalid_values) {
  SafetensorsFile f = with_config([](Json& c) { c["nheads"] = Json(5); });
  expect_has(model_load_error("nheads-5", f), {"hidden_dim 64", "not divisible by nheads 5"});

  f = with_config([](Json& c) { c["backbone"] = Json("vgg16"); });
  expect_has(model_load_error("vgg16", f), {"backbone \"vgg16\"", "resnet18", "resnet50"});

  f = with_config([](Json& c) { c["hidden_dim"] = Json("64"); });
  expect_has(model_load_error("string-hidden-dim", f), {"\"hidden_dim\"", "string", "number"});

  f = with_config([](Json& c) { c["dec_layers"] = Json(2.5); });
  expect_has(model_load_error("fractional-dec-layers", f), {"\"dec_layers\"", "not an integer"});

  f = with_config([](Json& c) { c["format"] = Json("official-v2"); });
  expect_has(model_load_error("format", f), {"format \"official-v2\""});

  f = with_config([](Json& c) { c["input_size"] = Json::array(); });
  expect_has(model_load_error("input-size", f), {"\"input_size\"", "[height, width]"});

  f = with_config([](Json& c) { c["sliding_window_stride"] = Json(9); });
  expect_has(model_load_error("stride", f), {"sliding_window_stride"});

  f = with_config([](Json& c) {
    Json idx = Json::array();
    for (int i : {0, 2, 1, 3}) idx.push_back(Json(i));
    c["return_interm_indices"] = idx;
  });
  expect_has(model_load_error("interm-order", f), {"return_interm_indices"});
}
END_TEST

TAPTR_TEST_IN("model-file", test_model_aliased_heads_differ) {
  SafetensorsFile f = fixture_weights();
  auto t = f.tensors.at("bbox_embed.0.layers.0.weight").clone();
  t[5][7] = static_cast<float>(t[5][7].item<float>() + 0.25f);
  f.tensors["bbox_embed.0.layers.0.weight"] = t;
  expect_has(model_load_error("alias-bbox", f),
             {"\"bbox_embed.0.layers.0.weight\"", "\"transformer.decoder.bbox_embed.0.layers.0.weight\"", "differ"});

  f = fixture_weights();
  auto u = f.tensors.at("transformer.decoder.class_embed.2.bias").clone();
  u[1] = static_cast<float>(u[1].item<float>() - 0.5f);
  f.tensors["transformer.decoder.class_embed.2.bias"] = u;
  expect_has(model_load_error("alias-class", f),
             {"\"class_embed.2.bias\"", "\"transformer.decoder.class_embed.2.bias\"", "differ"});

  // The same values in different dtypes are the same weights.
  f = fixture_weights();
  f.tensors["bbox_embed.1.layers.1.bias"] = f.tensors.at("bbox_embed.1.layers.1.bias").to(torch::kFloat32);
  const std::string path = write_weights("alias-dtypes", f);
  load_model_file(path);
  std::remove(path.c_str());
}
END_TEST

TAPTR_TEST_IN("model-file", test_model_save_load_round_trip) {
  const std::string dir = taptr_test::scratch_dir("model-file/save-load");
  TaptrModel model = load_model_file(taptr_test::fixture("tiny-r18.weights.safetensors"));
  // Make the values float32-only (not representable in F16) so a lossy save would show.
  {
    torch::NoGradGuard no_grad;
    state_tensor(model, "transformer.level_embed").add_(1.0f / 3.0f);
  }
  const std::string path = dir + "/saved.safetensors";
  save_model_file(path, model, {{"note", "round trip"}});
  SafetensorsFile raw = read_safetensors(path);
  ck_assert_str_eq(raw.metadata.at("note").c_str(), "round trip");
  ck_assert(raw.metadata.count("taptr.config") == 1);
  ck_assert_uint_eq(raw.tensors.size(), 319);
  for (const auto& kv : raw.tensors) ck_assert(kv.second.scalar_type() == torch::kFloat32);

  TaptrModel back = load_model_file(path);
  ck_assert(back->config().to_json() == model->config().to_json());
  auto a = state_entries(model), b = state_entries(back);
  ck_assert_uint_eq(a.size(), b.size());
  for (size_t i = 0; i < a.size(); ++i) {
    ck_assert_str_eq(a[i].first.c_str(), b[i].first.c_str());
    ck_assert_msg(bit_identical(a[i].second, b[i].second), "%s changed in the round trip", a[i].first.c_str());
  }

  // A random model of another config round-trips too, config included.
  ModelConfig c = ModelConfig::named("tiny-r18");
  c.enc_layers = 1;
  c.dec_layers = 2;
  c.corr_radius = 2;
  c.sliding_window_size = 6;
  c.sliding_window_stride = 3;
  c.input_height = 96;
  c.input_width = 160;
  c.dropout_update_query_between_window = 0.25;
  TaptrModel rnd = random_model(c, 5);
  const std::string path2 = dir + "/random.safetensors";
  save_model_file(path2, rnd);
  TaptrModel rnd_back = load_model_file(path2);
  ck_assert_msg(rnd_back->config().to_json() == c.to_json(), "config changed: %s -> %s", c.to_json().dump().c_str(),
                rnd_back->config().to_json().dump().c_str());
  auto ra = state_entries(rnd), rb = state_entries(rnd_back);
  ck_assert_uint_eq(ra.size(), rb.size());
  for (size_t i = 0; i < ra.size(); ++i)
    ck_assert_msg(bit_identical(ra[i].second, rb[i].second), "%s changed in the round trip", ra[i].first.c_str());
  std::remove(path.c_str());
  std::remove(path2.c_str());
}
END_TEST

TAPTR_TEST_IN("model-file", test_model_spec) {
  TaptrModel full = load_model_spec("full");
  ck_assert(full->config().to_json() == ModelConfig::named("full").to_json());
  ck_assert(full->config().to_json() == ModelConfig().to_json());
  auto entries = state_entries(full);
  int64_t values = 0;
  for (const auto& e : entries) values += e.second.numel();
  ck_assert_msg(entries.size() == 628, "full model: %zu state_dict entries, expected 628", entries.size());
  ck_assert_msg(values == 41975060, "full model: %lld values, expected 41,975,060", (long long)values);
  for (const auto& e : entries)
    ck_assert_msg(torch::isfinite(e.second).all().item<bool>(), "%s is not finite", e.first.c_str());

  TaptrModel tiny = load_model_spec("tiny-r18");
  ck_assert(tiny->config().to_json() == ModelConfig::named("tiny-r18").to_json());
  ck_assert_uint_eq(state_entries(tiny).size(), 319);

  TaptrModel from_file = load_model_spec(taptr_test::fixture("tiny-r18.weights.safetensors"));
  ck_assert(torch::equal(state_tensor(from_file, "transformer.level_embed"),
                         fixture_weights().tensors.at("transformer.level_embed").to(torch::kFloat32)));

  expect_has(expect_error("unknown spec", [] { load_model_spec("no-such-thing"); }), {"\"no-such-thing\"", "full"});
  const std::string gone = taptr_test::scratch_dir("model-file/spec") + "/gone.safetensors";
  expect_has(expect_error("missing file spec", [&] { load_model_spec(gone); }), {gone});
  expect_has(expect_error("unknown named config", [] { ModelConfig::named("huge"); }), {"\"huge\""});
}
END_TEST

// ---------------------------------------------------------------- TAP clips

namespace {

// A valid clip: T=4 frames of 8x10 (H x W), three queries.
std::map<std::string, torch::Tensor> clip_tensors() {
  std::map<std::string, torch::Tensor> t;
  t["video"] = torch::randint(0, 256, {4, 8, 10, 3}).to(torch::kUInt8);
  t["queries"] = torch::tensor({0.0f, 0.0f, 0.0f, 3.0f, 9.0f, 7.0f, 1.0f, 4.5f, 2.25f}, torch::kFloat32).reshape({3, 3});
  t["ground_truth.tracks"] = torch::zeros({3, 4, 2});
  return t;
}

std::string write_clip(const std::string& dir, const std::string& name, const std::map<std::string, torch::Tensor>& t) {
  const std::string path = dir + "/" + name + ".safetensors";
  write_safetensors(path, t, {{"taptr.clip", "{\"source\": \"test\"}"}});
  return path;
}

// read_tap_clip of a clip written into a scratch directory of its own must
// throw a taptr::Error naming the file; returns the message.
std::string clip_error(const std::string& name, const std::map<std::string, torch::Tensor>& t) {
  const std::string path = write_clip(taptr_test::scratch_dir("model-file/clip-" + name), name, t);
  std::string msg = expect_error(name.c_str(), [&] { read_tap_clip(path); });
  expect_has(msg, {path});
  return msg;
}

std::map<std::string, torch::Tensor> with_query(int64_t row, float t, float x, float y) {
  auto c = clip_tensors();
  auto q = c.at("queries").clone();
  q[row][0] = t;
  q[row][1] = x;
  q[row][2] = y;
  c["queries"] = q;
  return c;
}

}  // namespace

TAPTR_TEST_IN("tap-clip", test_tap_clip_valid) {
  const std::string dir = taptr_test::scratch_dir("model-file/clip-valid");
  auto t = clip_tensors();
  const std::string path = write_clip(dir, "ok", t);
  TapClip clip = read_tap_clip(path);
  ck_assert(torch::equal(clip.video, t.at("video")));
  ck_assert(torch::equal(clip.queries, t.at("queries")));
  ck_assert(clip.extra.size() == 1 && clip.extra.count("ground_truth.tracks") == 1);
  ck_assert_str_eq(clip.metadata.at("taptr.clip").c_str(), "{\"source\": \"test\"}");

  // Float64 queries load as float32; queries on the far border are inside.
  auto t64 = with_query(1, 3, 9, 7);
  t64["queries"] = t64.at("queries").to(torch::kFloat64);
  ck_assert(read_tap_clip(write_clip(dir, "f64", t64)).queries.scalar_type() == torch::kFloat32);

  TapClip a = read_tap_clip(taptr_test::fixture("clip-a.safetensors"));
  ck_assert(a.video.sizes() == torch::IntArrayRef({13, 128, 128, 3}));
  ck_assert(a.queries.sizes() == torch::IntArrayRef({12, 3}));
  ck_assert(a.extra.count("ref.tracks") == 1);
}
END_TEST

TAPTR_TEST_IN("tap-clip", test_tap_clip_missing_video) {
  auto c = clip_tensors();
  c.erase("video");
  expect_has(clip_error("no-video", c), {"not a TAP clip", "tensor \"video\"", "missing"});
}
END_TEST

TAPTR_TEST_IN("tap-clip", test_tap_clip_missing_queries) {
  auto c = clip_tensors();
  c.erase("queries");
  expect_has(clip_error("no-queries", c), {"not a TAP clip", "tensor \"queries\"", "missing"});
}
END_TEST

TAPTR_TEST_IN("tap-clip", test_tap_clip_video_dtype_rank) {
  auto c = clip_tensors();
  c["video"] = c.at("video").to(torch::kFloat32);
  expect_has(clip_error("video-f32", c), {"\"video\"", "uint8 [T, H, W, 3]", "Float [4, 8, 10, 3]"});

  c = clip_tensors();
  c["video"] = c.at("video").select(3, 0).contiguous();  // [T, H, W]
  expect_has(clip_error("video-rank3", c), {"\"video\"", "uint8 [T, H, W, 3]", "[4, 8, 10]"});

  c = clip_tensors();
  c["video"] = torch::zeros({5}, torch::kUInt8);
  expect_has(clip_error("video-rank1", c), {"\"video\"", "[5]"});

  c = clip_tensors();
  c["video"] = torch::zeros({4, 8, 10, 4}, torch::kUInt8);  // RGBA
  expect_has(clip_error("video-rgba", c), {"\"video\"", "[4, 8, 10, 4]"});

  c = clip_tensors();
  c["video"] = torch::zeros({0, 8, 10, 3}, torch::kUInt8);
  expect_has(clip_error("video-no-frames", c), {"\"video\"", "empty"});

  c = clip_tensors();
  c["video"] = torch::zeros({4, 1, 1, 3}, torch::kUInt8);
  expect_has(clip_error("video-1x1", c), {"\"video\"", "2x2"});
}
END_TEST

TAPTR_TEST_IN("tap-clip", test_tap_clip_queries_shape) {
  auto c = clip_tensors();
  c["queries"] = torch::zeros({3, 2});
  expect_has(clip_error("queries-n2", c), {"\"queries\"", "[N, 3]"});

  c = clip_tensors();
  c["queries"] = torch::zeros({3});
  expect_has(clip_error("queries-1d", c), {"\"queries\"", "[N, 3]"});

  c = clip_tensors();
  c["queries"] = torch::zeros({0, 3});
  expect_has(clip_error("queries-none", c), {"\"queries\"", "no points"});

  c = clip_tensors();
  c["queries"] = c.at("queries").to(torch::kInt32);
  expect_has(clip_error("queries-i32", c), {"\"queries\"", "float32"});

  c = clip_tensors();
  c["queries"] = c.at("queries").to(torch::kFloat16);
  expect_has(clip_error("queries-f16", c), {"\"queries\"", "float32"});
}
END_TEST

TAPTR_TEST_IN("tap-clip", test_tap_clip_query_nan) {
  expect_has(clip_error("query-nan", with_query(1, 0, std::nanf(""), 1)), {"query 1 ", "x=nan", "not a finite number"});
  expect_has(clip_error("query-inf", with_query(2, 0, 1, std::numeric_limits<float>::infinity())),
             {"query 2 ", "y=inf", "not a finite number"});
  expect_has(clip_error("query-nan-t", with_query(0, std::nanf(""), 1, 1)), {"query 0 ", "not a finite number"});
}
END_TEST

TAPTR_TEST_IN("tap-clip", test_tap_clip_query_fractional_frame) {
  expect_has(clip_error("query-frame-2.5", with_query(1, 2.5f, 1, 1)), {"query 1 ", "t=2.5", "integer", "[0, 3]"});
}
END_TEST

TAPTR_TEST_IN("tap-clip", test_tap_clip_query_frame_beyond_clip) {
  expect_has(clip_error("query-frame-T", with_query(2, 4, 1, 1)), {"query 2 ", "t=4", "[0, 3]"});
  expect_has(clip_error("query-frame-negative", with_query(0, -1, 1, 1)), {"query 0 ", "t=-1", "[0, 3]"});
}
END_TEST

TAPTR_TEST_IN("tap-clip", test_tap_clip_query_x_outside) {
  expect_has(clip_error("query-x-outside", with_query(1, 0, 9.5f, 1)),
             {"query 1 ", "x=9.5", "outside the 10x8 frame", "x in [0, 9]"});
  expect_has(clip_error("query-x-negative", with_query(0, 0, -0.25f, 1)), {"query 0 ", "x=-0.25", "outside"});
}
END_TEST

TAPTR_TEST_IN("tap-clip", test_tap_clip_query_negative_y) {
  expect_has(clip_error("query-y-negative", with_query(2, 0, 1, -0.5f)), {"query 2 ", "y=-0.5", "outside", "y in [0, 7]"});
  expect_has(clip_error("query-y-outside", with_query(2, 0, 1, 7.5f)), {"query 2 ", "y=7.5", "y in [0, 7]"});
}
END_TEST

TAPTR_TEST_IN("tap-clip", test_tap_clip_not_safetensors) {
  const std::string junk = taptr_test::scratch_dir("model-file/clip-junk") + "/junk.safetensors";
  write_bytes(junk, "this is not a clip");
  expect_has(expect_error("junk clip", [&] { read_tap_clip(junk); }), {junk});
}
END_TEST


TAPTR_TEST_IN("safetensors", test_safetensors_element_count_overflow) {
  // 2^32 x 2^32 elements wrap a 64-bit count to 0 if multiplied unchecked.
  expect_corrupt("numel-overflow",
                 st_bytes(one_tensor("{\"dtype\": \"U8\", \"shape\": [4294967296, 4294967296], \"data_offsets\": [0, 0]}"), ""),
                 {"\"t\"", "implausible"});
  // Empty, but with strides beyond 64 bits.
  expect_corrupt("empty-huge-shape",
                 st_bytes(one_tensor("{\"dtype\": \"F64\", \"shape\": [0, 1099511627776, 1099511627776], \"data_offsets\": [0, 0]}"), ""),
                 {"\"t\"", "implausible"});
}
END_TEST

TAPTR_TEST_IN("safetensors", test_safetensors_overlapping_tensors) {
  // Tensors may not share bytes: a small file could otherwise name the same
  // data over and over and make the reader allocate many times its size.
  const std::string f32 = "{\"dtype\": \"F32\", \"shape\": [2], \"data_offsets\": [0, 8]}";
  expect_corrupt("overlap-same",
                 st_bytes("{\"a\": " + f32 + ", \"b\": " + f32 + "}", kEightBytes), {"\"b\"", "overlap", "\"a\""});
  expect_corrupt("overlap-inside",
                 st_bytes("{\"a\": " + f32 + ", \"b\": {\"dtype\": \"U8\", \"shape\": [2], \"data_offsets\": [3, 5]}}",
                          kEightBytes),
                 {"\"b\"", "overlap", "\"a\""});
  expect_corrupt("overlap-before",
                 st_bytes("{\"a\": {\"dtype\": \"U8\", \"shape\": [4], \"data_offsets\": [4, 8]}, "
                          "\"b\": {\"dtype\": \"U8\", \"shape\": [5], \"data_offsets\": [0, 5]}}",
                          kEightBytes),
                 {"\"b\"", "overlap", "\"a\""});
  // Adjacent ranges, and empty tensors anywhere, are fine.
  const std::string path = taptr_test::scratch_dir("model-file/adjacent") + "/ok.safetensors";
  write_bytes(path, st_bytes("{\"a\": {\"dtype\": \"U8\", \"shape\": [4], \"data_offsets\": [4, 8]}, "
                             "\"b\": {\"dtype\": \"I32\", \"shape\": [1], \"data_offsets\": [0, 4]}, "
                             "\"c\": {\"dtype\": \"F32\", \"shape\": [0], \"data_offsets\": [2, 2]}}",
                             kEightBytes));
  ck_assert_uint_eq(read_safetensors(path).tensors.size(), 3);
}
END_TEST

TAPTR_TEST_IN("safetensors", test_safetensors_directory) {
  const std::string dir = taptr_test::scratch_dir("model-file/directory");
  std::string msg = expect_error("directory", [&] { read_safetensors(dir); });
  expect_has(msg, {dir, "not a regular file"});
}
END_TEST

TAPTR_TEST_IN("safetensors", test_safetensors_unsupported_dtype_on_write) {
  const std::string path = taptr_test::scratch_dir("model-file/complex") + "/out.safetensors";
  std::string msg = expect_error("complex", [&] {
    write_safetensors(path, {{"z", torch::zeros({2}, torch::kComplexFloat)}});
  });
  expect_has(msg, {path, "\"z\"", "ComplexFloat"});
  ck_assert(!exists(path));
}
END_TEST

TAPTR_TEST_IN("model-file", test_model_config_out_of_range_numbers) {
  SafetensorsFile f = with_config([](Json& c) { c["dec_layers"] = Json(int64_t(4294967297)); });
  expect_has(model_load_error("dec-layers-narrowing", f), {"\"dec_layers\"", "out of range"});
  f = with_config([](Json& c) { c["hidden_dim"] = Json(int64_t(4294967360)); });
  expect_has(model_load_error("hidden-dim-narrowing", f), {"\"hidden_dim\"", "out of range"});
  f = fixture_weights();
  {
    std::string text = f.metadata.at("taptr.config");
    const std::string key = "\"pe_temperatureH\": 10";
    auto pos = text.find(key);
    ck_assert(pos != std::string::npos);
    text.replace(pos, key.size(), "\"pe_temperatureH\": 1e999");
    f.metadata["taptr.config"] = text;
  }
  expect_has(model_load_error("infinite-temperature", f), {"taptr.config", "out of range"});
  f = with_config([](Json& c) { c["hidden_dim"] = Json(8192); });
  expect_has(model_load_error("hidden-dim-huge", f), {"hidden_dim must be at most"});
}
END_TEST

// A tiny file (one 2-value tensor, about 1 KB with its config) declaring
// the largest config: it fails before the model is built (which would
// allocate and initialise about 1e11 values), in well under a second, with
// one line that names the file and says why. Catches the old behaviour: the
// model of the config was built first, then the tensors compared with it.
TAPTR_TEST_IN("json", test_tiny_file_with_a_huge_config_fails_fast) {
  SafetensorsFile f;
  f.tensors["backbone.0.body.conv1.weight"] = torch::ones({2});
  ModelConfig c = ModelConfig::named("full");
  c.hidden_dim = 4096;
  c.dim_feedforward = 65536;
  c.enc_layers = 64;
  c.dec_layers = 64;
  f.metadata["taptr.config"] = c.to_json().dump();
  const std::string path = write_weights("huge-config", f);
  struct stat st;
  ck_assert(::stat(path.c_str(), &st) == 0 && st.st_size < 2048);
  const auto t0 = std::chrono::steady_clock::now();
  const std::string msg = expect_error("huge config", [&] { load_model_file(path); });
  const double took = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
  ck_assert_msg(took < 0.5, "took %g s", took);
  expect_has(msg, {path, "at least", "hidden_dim 4096", "not that model's weights"});
  ck_assert_msg(msg.find('\n') == std::string::npos, "more than one line: %s", msg.c_str());
  // The bound is below every real model: the test model still loads.
  load_model_file(std::string(std::getenv("TAPTR_TEST_DATA") ? std::getenv("TAPTR_TEST_DATA") : "tests/data") +
                  "/official-v1/tiny-r18.weights.safetensors");
  std::remove(path.c_str());
}
END_TEST

// The names and shapes a file is checked against before the model is
// built: those of the built model, for the named configs and one far from
// them; models built afterwards are initialised as usual, and ordinary
// tensor work goes on (the dispatch keys are restored).
TAPTR_TEST_IN("json", test_expected_shapes_match_the_built_model) {
  std::vector<ModelConfig> configs = {ModelConfig::named("tiny-r18"), ModelConfig::named("small"),
                                      ModelConfig::named("full")};
  configs.push_back(taptr_test::far_config());
  for (const auto& c : configs) {
    const auto expected = expected_state_shapes(c);
    TaptrModel m(c);
    std::vector<std::pair<std::string, std::vector<int64_t>>> built;
    for (const auto& p : m->named_parameters(true)) built.emplace_back(p.key(), p.value().sizes().vec());
    for (const auto& b : m->named_buffers(true)) built.emplace_back(b.key(), b.value().sizes().vec());
    ck_assert_msg(!expected.empty(), "%s: no expected shapes", c.backbone.c_str());
    ck_assert_msg(expected == built, "%s: %zu expected entries, %zu built", c.backbone.c_str(), expected.size(),
                  built.size());
    // The weights were initialised as usual (not left to the meta backend).
    ck_assert(m->named_parameters(true)[0].value().abs().sum().item<double>() > 0);
  }
  ck_assert(torch::allclose(torch::ones({3}).abs() * 2, torch::full({3}, 2.0)));
}
END_TEST

int main() {
  taptr::prefer_avx512_kernels();  // as the tools and the element do
  taptr::set_cpu_threads(2);
  return taptr_test::run_cases("model-file", {
    // Its own case (meson test model-file-locale), as it needs a locale that
    // may not be installed: it reports SKIP without one.
    {"locale", 0, false, "locale"},
    {"json", 0, true},
    {"safetensors", 0, true},
    {"model-file", 300, true},
    {"tap-clip", 0, true},
  });
}
