/* viewer.h: `nimbus view` (viewer.c). */
#ifndef NB_VIEWER_H
#define NB_VIEWER_H

/* argv as for `nimbus render`, plus --script "cmd;cmd;...": commands run
 * in order, `wait` waiting until the full frame of the current state is on
 * screen: pause, overlay=off, key=GLFW_KEY, yaw=DEG, pitch=DEG,
 * distance=D, resize=WxH, screenshot=FILE.png, orbit=SECONDS (turn the
 * camera as if D were held, then print the frame rate shown), report (the
 * full frame's time), passes=K, wait-passes, sleep=SECONDS, quit.  A
 * command that cannot be done ends the viewer with status 1.  Returns the
 * exit status. */
int nb_viewer_main(int argc, char **argv);

/* The GLFW version the viewer runs with. */
const char *nb_viewer_glfw_version(void);

#endif
