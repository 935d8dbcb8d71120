"""allscan_sim"""
