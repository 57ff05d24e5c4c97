#pragma once

/// A small HTTP + WebSocket server for the live viewer (docs/viewer.md):
/// GET of any path but /stream answers with one page (the viewer, built by
/// the caller); a WebSocket on /stream receives every message broadcast()
/// after it connected. Built on websocketpp (Debian libwebsocketpp-dev) over
/// Boost.Asio (libboost-dev); its I/O runs on its own thread, so broadcast()
/// may be called from the pipeline's thread. Header-only like the library;
/// the program that includes it links Threads::Threads. C++17 with GCC:
/// websocketpp 0.8.2 (Debian's, the latest release) is not valid C++20 and
/// GCC refuses it (zaphoyd/websocketpp issues 991, 1124); Clang accepts it.

#include <atomic>
#include <cstdint>
#include <mutex>
#include <set>
#include <stdexcept>
#include <string>
#include <thread>
#include <utility>
#include <websocketpp/config/asio_no_tls.hpp>
#include <websocketpp/server.hpp>

namespace presentpostures::adapters {

class WsViewServer {
 public:
  /// Listens on 127.0.0.1 (or every interface with `any_interface`) at
  /// `port` (0: the kernel picks one, see port()). Throws std::runtime_error
  /// when it cannot listen.
  WsViewServer(std::string page, std::uint16_t port, bool any_interface = false) : page_(std::move(page)) {
    server_.clear_access_channels(websocketpp::log::alevel::all);
    server_.clear_error_channels(websocketpp::log::elevel::all);
    server_.init_asio();
    server_.set_reuse_addr(true);
    server_.set_http_handler([this](websocketpp::connection_hdl hdl) {
      const auto connection = server_.get_con_from_hdl(hdl);
      connection->set_status(websocketpp::http::status_code::ok);
      connection->append_header("Content-Type", "text/html; charset=utf-8");
      connection->append_header("Cache-Control", "no-store");
      connection->set_body(page_);
    });
    server_.set_validate_handler([this](websocketpp::connection_hdl hdl) {
      return server_.get_con_from_hdl(hdl)->get_resource() == "/stream";
    });
    server_.set_open_handler([this](websocketpp::connection_hdl hdl) {
      std::lock_guard<std::mutex> lock(mutex_);
      clients_.insert(hdl);
    });
    server_.set_close_handler([this](websocketpp::connection_hdl hdl) {
      std::lock_guard<std::mutex> lock(mutex_);
      clients_.erase(hdl);
    });
    server_.set_fail_handler([this](websocketpp::connection_hdl hdl) {
      std::lock_guard<std::mutex> lock(mutex_);
      clients_.erase(hdl);
    });
    websocketpp::lib::error_code error;
    const auto address =
        any_interface ? boost::asio::ip::address_v4::any() : boost::asio::ip::address_v4::loopback();
    server_.listen(boost::asio::ip::tcp::endpoint(address, port), error);
    if (error)
      throw std::runtime_error("ws_view: cannot listen on port " + std::to_string(port) + ": " +
                               error.message());
    boost::system::error_code endpoint_error;
    port_ = server_.get_local_endpoint(endpoint_error).port();
    if (endpoint_error) throw std::runtime_error("ws_view: no local endpoint: " + endpoint_error.message());
    server_.start_accept(error);
    if (error) throw std::runtime_error("ws_view: cannot accept: " + error.message());
    thread_ = std::thread([this] { server_.run(); });
  }

  WsViewServer(const WsViewServer&) = delete;
  WsViewServer& operator=(const WsViewServer&) = delete;

  ~WsViewServer() { stop(); }

  std::uint16_t port() const { return port_; }

  /// Number of open WebSocket connections.
  std::size_t clients() const {
    std::lock_guard<std::mutex> lock(mutex_);
    return clients_.size();
  }

  /// Sends `message` (a text frame) to every open connection, from the I/O thread.
  void broadcast(std::string message) {
    if (stopped_) return;
    boost::asio::post(server_.get_io_service(), [this, text = std::move(message)] {
      std::set<websocketpp::connection_hdl, std::owner_less<websocketpp::connection_hdl>> clients;
      {
        std::lock_guard<std::mutex> lock(mutex_);
        clients = clients_;
      }
      for (const auto& hdl : clients) {
        websocketpp::lib::error_code error;
        server_.send(hdl, text, websocketpp::frame::opcode::text, error);
        if (error) ++send_errors_;
      }
    });
  }

  /// Messages that could not be sent (a client that went away).
  std::uint64_t send_errors() const { return send_errors_; }

  /// Closes the connections and the listener and joins the I/O thread. Idempotent.
  void stop() {
    if (stopped_.exchange(true)) return;
    boost::asio::post(server_.get_io_service(), [this] {
      websocketpp::lib::error_code error;
      server_.stop_listening(error);
      std::set<websocketpp::connection_hdl, std::owner_less<websocketpp::connection_hdl>> clients;
      {
        std::lock_guard<std::mutex> lock(mutex_);
        clients = clients_;
      }
      for (const auto& hdl : clients)
        server_.close(hdl, websocketpp::close::status::going_away, "server stops", error);
    });
    // Connections close gracefully; stop the loop if that takes long (a client that does not answer).
    for (int i = 0; i < 200 && clients() > 0; ++i) std::this_thread::sleep_for(std::chrono::milliseconds(10));
    server_.stop();
    if (thread_.joinable()) thread_.join();
  }

 private:
  using Server = websocketpp::server<websocketpp::config::asio>;
  std::string page_;
  Server server_;
  std::uint16_t port_ = 0;
  mutable std::mutex mutex_;
  std::set<websocketpp::connection_hdl, std::owner_less<websocketpp::connection_hdl>> clients_;
  std::atomic<bool> stopped_{false};
  std::atomic<std::uint64_t> send_errors_{0};
  std::thread thread_;
};

}  // namespace presentpostures::adapters
