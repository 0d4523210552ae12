/*
 * pernnbot: bridge.cpp -- UDP link to the Python controller on 127.0.0.1.
 *
 * Copyright (C) 2026 the pernn authors
 * GPL-2.0-or-later: see the header of protocol.h and COPYING in this folder.
 *
 * The socket is connect()ed to the controller's port, so the kernel drops datagrams from any
 * other sender, and a controller that has gone away shows up as ECONNREFUSED at once instead
 * of a timeout.
 */
#include "bridge.h"

#include <arpa/inet.h>
#include <errno.h>
#include <netinet/in.h>
#include <poll.h>
#include <string.h>
#include <sys/socket.h>
#include <time.h>
#include <unistd.h>

static double monotonic() {
    struct timespec ts;
    clock_gettime(CLOCK_MONOTONIC, &ts);
    return ts.tv_sec + 1e-9 * ts.tv_nsec;
}

bool Bridge::open(int port, double timeout_s, std::string &error) {
    close();
    timeout_s_ = timeout_s;
    fd_ = socket(AF_INET, SOCK_DGRAM, 0);
    if (fd_ < 0) {
        error = std::string("socket: ") + strerror(errno);
        return false;
    }
    struct sockaddr_in peer;
    memset(&peer, 0, sizeof(peer));
    peer.sin_family = AF_INET;
    peer.sin_port = htons((uint16_t)port);
    peer.sin_addr.s_addr = htonl(INADDR_LOOPBACK);
    if (connect(fd_, (struct sockaddr *)&peer, sizeof(peer)) < 0) {
        error = std::string("connect 127.0.0.1: ") + strerror(errno);
        close();
        return false;
    }
    return true;
}

void Bridge::send(uint32_t seq, int32_t event, int32_t status, const double *values) {
    ObsMsg msg;
    memcpy(msg.magic, PNB_OBS_MAGIC, 4);
    msg.seq = seq;
    msg.event = event;
    msg.status = status;
    memcpy(msg.values, values, sizeof(msg.values));
    ::send(fd_, &msg, sizeof(msg), 0);
}

bool Bridge::exchange(uint32_t seq, int32_t status, const double *values, ActMsg &act,
                      std::string &error) {
    if (fd_ < 0) {
        error = "bridge not open";
        return false;
    }
    send(seq, PNB_EVENT_OBS, status, values);
    const double deadline = monotonic() + timeout_s_;
    for (;;) {
        const double left = deadline - monotonic();
        if (left <= 0) {
            error = "no action from the controller within " + std::to_string(timeout_s_) + " s";
            return false;
        }
        struct pollfd pfd = {fd_, POLLIN, 0};
        int r = poll(&pfd, 1, (int)(left * 1000.0) + 1);
        if (r < 0) {
            if (errno == EINTR) continue;
            error = std::string("poll: ") + strerror(errno);
            return false;
        }
        if (r == 0) continue;
        ActMsg in;
        ssize_t n = recv(fd_, &in, sizeof(in), 0);
        if (n < 0) {
            if (errno == EINTR || errno == EAGAIN) continue;
            error = std::string("controller gone (") + strerror(errno) + ")";
            return false;
        }
        if (n != (ssize_t)sizeof(in) || memcmp(in.magic, PNB_ACT_MAGIC, 4) != 0) continue;
        if (in.seq != seq) continue; /* stale reply to an earlier tick */
        act = in;
        return true;
    }
}

void Bridge::sendEnd(uint32_t seq, int32_t status, const double *values) {
    if (fd_ >= 0) send(seq, PNB_EVENT_END, status, values);
}

void Bridge::close() {
    if (fd_ >= 0) {
        ::close(fd_);
        fd_ = -1;
    }
}
