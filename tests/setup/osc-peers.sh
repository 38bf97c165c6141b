# liblo's oscdump and oscsend: an OSC implementation independent of ours.
apt_install liblo-tools
