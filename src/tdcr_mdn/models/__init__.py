"""tdcr_mdn.models"""
