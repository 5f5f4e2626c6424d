"""tdcr_mdn.robot"""
