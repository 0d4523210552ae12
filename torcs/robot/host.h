/*
 * pernnbot: host.h -- run a stock TORCS robot (berniw, inferno, bt, ...) inside pernnbot.
 *
 * Copyright (C) 2026 the pernn authors
 * GPL-2.0-or-later: see the header of protocol.h and COPYING in this folder.
 *
 * The stock robot's module is dlopen()ed and its robot interface is called exactly as the race
 * engine would call it, with the stock robot's own index (its data folder, e.g.
 * drivers/berniw/3/, and its car setup are then used). pernnbot reads the controls it set on
 * the car every tick: those are the expert's actions that are logged. If the same module is
 * also racing as an opponent, dlopen() returns the already loaded copy, just as TORCS shares
 * one module between several of its cars.
 */
#ifndef PERNNBOT_HOST_H
#define PERNNBOT_HOST_H

#include <string>

#include <car.h>
#include <raceman.h>
#include <robot.h>
#include <tgf.h>
#include <track.h>

class HostedRobot {
  public:
    ~HostedRobot();
    /* Load lib, call its entry function `module`, pick the interface with this index. */
    bool load(const std::string &lib, const std::string &module, int index, std::string &error);
    bool loaded() const { return itf_.rbDrive != NULL; }
    int index() const { return index_; }

    void newTrack(tTrack *track, void *carHandle, void **carParmHandle, tSituation *s);
    void newRace(tCarElt *car, tSituation *s);
    /* Forward one tick. Returns 0, or the signal number (SIGSEGV, SIGBUS, SIGFPE, SIGILL) when
     * the hosted robot faulted inside its drive function: the fault is caught, the robot is
     * marked crashed and never called again (pitCmd, endRace and shutdown become no-ops), so
     * the episode can end with a status instead of taking the simulator down. */
    int drive(tCarElt *car, tSituation *s);
    bool crashed() const { return crashed_ != 0; }
    int pitCmd(tCarElt *car, tSituation *s);
    void endRace(tCarElt *car, tSituation *s);
    void shutdown();

  private:
    void *handle_ = NULL;
    int index_ = 0;
    tRobotItf itf_ = {NULL, NULL, NULL, NULL, NULL, NULL, 0};
    bool shut_ = false;
    int crashed_ = 0; /* the signal the hosted robot faulted with, 0 = never */
};

#endif
