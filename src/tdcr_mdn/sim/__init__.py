"""tdcr_mdn.sim"""
