#include <boost/asio.hpp>
#include <catch2/catch.hpp>
#include <chrono>
#include <condition_variable>
#include <mutex>
#include <presentpostures/adapters/ws_view.hpp>
#include <string>
#include <thread>
#include <vector>
#include <websocketpp/client.hpp>
#include <websocketpp/config/asio_no_tls_client.hpp>

using presentpostures::adapters::WsViewServer;

namespace {

// Generous: the machine running the tests may be loaded.
constexpr auto patience = std::chrono::seconds(60);

/// A websocketpp client on its own thread that records the messages it gets.
class Client {
 public:
  explicit Client(const std::string& uri) {
    client_.clear_access_channels(websocketpp::log::alevel::all);
    client_.clear_error_channels(websocketpp::log::elevel::all);
    client_.init_asio();
    client_.set_message_handler([this](websocketpp::connection_hdl, Endpoint::message_ptr message) {
      std::lock_guard<std::mutex> lock(mutex_);
      messages_.push_back(message->get_payload());
      changed_.notify_all();
    });
    client_.set_open_handler([this](websocketpp::connection_hdl) { set(opened_); });
    client_.set_fail_handler([this](websocketpp::connection_hdl) { set(failed_); });
    client_.set_close_handler([this](websocketpp::connection_hdl) { set(closed_); });
    websocketpp::lib::error_code error;
    auto connection = client_.get_connection(uri, error);
    REQUIRE_FALSE(error);
    client_.connect(connection);
    thread_ = std::thread([this] { client_.run(); });
  }
  ~Client() {
    client_.stop();
    thread_.join();
  }
  /// Waits until `predicate` holds (under the lock); false on timeout.
  template <class Predicate>
  bool wait(Predicate predicate) {
    std::unique_lock<std::mutex> lock(mutex_);
    return changed_.wait_for(lock, patience, [&] { return predicate(); });
  }
  std::vector<std::string> messages_;
  bool opened_ = false, failed_ = false, closed_ = false;

 private:
  using Endpoint = websocketpp::client<websocketpp::config::asio_client>;
  void set(bool& flag) {
    std::lock_guard<std::mutex> lock(mutex_);
    flag = true;
    changed_.notify_all();
  }
  Endpoint client_;
  std::mutex mutex_;
  std::condition_variable changed_;
  std::thread thread_;
};

std::string http_get(std::uint16_t port, const std::string& path) {
  boost::asio::io_context io;
  boost::asio::ip::tcp::socket socket(io);
  socket.connect({boost::asio::ip::address_v4::loopback(), port});
  const std::string request = "GET " + path + " HTTP/1.1\r\nHost: 127.0.0.1\r\nConnection: close\r\n\r\n";
  boost::asio::write(socket, boost::asio::buffer(request));
  std::string response;
  boost::system::error_code error;
  char buffer[4096];
  while (true) {
    const std::size_t n = socket.read_some(boost::asio::buffer(buffer), error);
    response.append(buffer, n);
    if (error) break;
  }
  return response;
}

}  // namespace

TEST_CASE("ws_view: serves the page and streams every broadcast to a client in order", "[ws_view]") {
  const std::string page = "<!DOCTYPE html><html><body>viewer page</body></html>";
  WsViewServer server(page, 0);
  REQUIRE(server.port() != 0);
  const std::string response = http_get(server.port(), "/");
  CHECK(response.rfind("HTTP/1.1 200", 0) == 0);
  CHECK(response.find("text/html") != std::string::npos);
  CHECK(response.size() >= page.size());
  CHECK(response.compare(response.size() - page.size(), page.size(), page) == 0);

  Client client("ws://127.0.0.1:" + std::to_string(server.port()) + "/stream");
  REQUIRE(client.wait([&] { return client.opened_ || client.failed_; }));
  REQUIRE(client.opened_);
  // The server registers the connection on its own thread.
  const auto deadline = std::chrono::steady_clock::now() + patience;
  while (server.clients() == 0 && std::chrono::steady_clock::now() < deadline)
    std::this_thread::sleep_for(std::chrono::milliseconds(5));
  REQUIRE(server.clients() == 1);
  constexpr int count = 500;
  for (int i = 0; i < count; ++i) server.broadcast("{\"type\":\"frame\",\"i\":" + std::to_string(i) + "}");
  REQUIRE(client.wait([&] { return client.messages_.size() >= count; }));
  for (int i = 0; i < count; ++i)
    CHECK(client.messages_[static_cast<std::size_t>(i)] ==
          "{\"type\":\"frame\",\"i\":" + std::to_string(i) + "}");
  server.stop();
  CHECK(client.wait([&] { return client.closed_; }));
  CHECK(server.send_errors() == 0);
  server.broadcast("after stop");  // ignored, no crash
}

TEST_CASE("ws_view: a WebSocket on another path is refused", "[ws_view]") {
  WsViewServer server("page", 0);
  Client client("ws://127.0.0.1:" + std::to_string(server.port()) + "/other");
  REQUIRE(client.wait([&] { return client.opened_ || client.failed_; }));
  CHECK(client.failed_);
  CHECK_FALSE(client.opened_);
  CHECK(server.clients() == 0);
}
